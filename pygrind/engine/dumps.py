"""Deck lines for the contact dumps the energy extraction reads, and their column map.

Two computes, `pair/gran/local` and `wall/gran/local`, both of group all (ball-ball and ball-wall
contacts carry no rock energy, but the extractor sums every contact force on every particle to get
its acceleration at the sampled step, see `pygrind.energy.extract.frame_accelerations`), each with
the keywords
``id force_normal force_tangential history delta``. LIGGGHTS fills them in a fixed order whatever
order is listed (LIGGGHTS-NOTES): id(3) force_normal(3) force_tangential(3) history(3) delta(1),
13 values; the dumps write 12 of them, leaving out the pair's periodic flag and the wall's triangle
index: [id_a, id_b, fn(3), ft(3), shear(3), delta] with id_a, id_b = the two atom ids (pair) or the
mesh index and the atom id (wall). The history of `tangential history` is the shear displacement
vector (3 values, m).

With the atoms dump (below, the default) the pair dump writes only [id_a, id_b, shear(3)]
(PAIR_SHEAR_COLUMNS, spec "pair_layout" = "shear"): the overlap, F_n and F_t of a pair follow from
the two particles' exact positions, velocities and radii and the contact law
(`pygrind.energy.extract.complete_pair_frames`, checked row by row against LIGGGHTS' own rows in
tests/test_energy_pair_rows.py), and only the shear history is a path integral the atoms do not
hold. Pair rows are most of all rows, so the short layout writes far fewer numbers. It is also
independent of the rank layout: on 2 or more ranks the compute re-evaluates a pair whose partner
is a ghost atom with the ghost's velocity from the step's forward communication (the half-step
velocity), so some of the full layout's pair rows carry a wrong F_n at 2 ranks (none at 1 rank;
docs/validation.md, design measurements). Wall rows keep the full layout: their normal is the mesh's.

From these 13 numbers per contact and the known contact law (kn, C_n, kt, C_t, mu per type pair,
:mod:`pygrind.quantities`) the extractor recovers, at each sample,
  * the normal approach speed u = (F_n - kn delta) / C_n  (F_n signed: Fn = kn delta + C_n u,
    `normal_model_hooke_stiffness.h` with absolute damping), so the normal damping power C_n u²
    of Eq. (3.4) is exact at every sample, without velocities or positions in the dump;
  * the tangential state: stick (|kt s| < mu |F_n|, F_t = -kt s - C_t v_t, so v_t is exact) or
    slip (F_t = mu |F_n|, no viscous term), see `tangential_model_history.h`; F_n there is the
    normal force at the step's half-step velocities, reconstructed from the particles' accelerations
    that the two dumps give when summed (`pygrind.energy.extract.frame_accelerations`).

A third dump, binary `dump custom` (file name ``*.bin``, :class:`pygrind.engine.dumpfiles.BinaryCustomParser`)
of every atom's position, velocity and angular velocity (ATOM_COLUMNS) at the same steps, gives the relative tangential velocity of every contact
(`pygrind.energy.extract.tangential_velocity_parts`): the one number the forces hide while a
contact slides. Without it the extractor carries the speed over from the contact's stick samples,
and a contact that slides from touch to release (a rock grazing a ball or a lifter) has none: in the
base-case mill such contacts made the largest per-contact errors of the sampled mode (the
reference, every step, found their speed only at the step where F_n changes sign). Walls move as
U + W x r (the drum's rotation, `wall_omega_rad_s` about `wall_axis`; `wall_velocity_m_s` for a
translated test wall).

Sampling (cfg.energy.samples_per_contact = n_s): the dump is written every
``every = max(1, floor(T_min / (n_s dt)))`` steps, where T_min is the shortest undamped contact
duration of any particle pair or particle-wall pair (Eq. 3.3). A linear spring-dashpot contact lasts
π/ω_d ≥ T_min whatever the impact speed, so every contact is sampled at least n_s - 1 times; the
motion between samples is reconstructed from the same law (:mod:`pygrind.energy.reconstruct`).
Reference mode dumps every step.

Cost and accuracy against the every-step reference are measured by `scripts/bench_energy.py` and
`scripts/compare_energy_modes.py` (figures in docs/validation.md, design measurements, and in
docs/energy.md). The normal damping work is insensitive to the interval (reconstruction with the
law); the tangential work per contact is what degrades as the interval grows.
"""
from __future__ import annotations

import math

from ..config import MillConfig
from ..geometry import DRUM_AXIS, GRAVITY_M_S2
from ..quantities import MillQuantities
from .deck import CYLINDER_FIX, cylinder_wall_omega
from .frame import WORLD_OF_ENGINE, world_columns, world_order
from .mesh import shell_facet_count

PAIR_COMPUTE = "cpgl"
WALL_COMPUTE = "cwgl"
KEYWORDS = "id force_normal force_tangential history delta"
HISTORY_WIDTH = 3  # shearx sheary shearz of tangential history (rolling_friction cdt keeps none)

PAIR_COLUMNS = {
    "id1": "atom id of particle i (-)", "id2": "atom id of particle j (-)",
    "fnx": "normal contact force on i, x (N), along the line of centres",
    "fny": "normal contact force on i, y (N)", "fnz": "normal contact force on i, z (N)",
    "ftx": "tangential contact force on i, x (N)", "fty": "tangential contact force on i, y (N)",
    "ftz": "tangential contact force on i, z (N)",
    "shx": "tangential spring (shear history) displacement, x (m)", "shy": "shear history y (m)",
    "shz": "shear history z (m)", "delta": "normal overlap r_i + r_j - |x_i - x_j| (m)",
}
WALL_COLUMNS = {
    "mesh": "mesh index in fix wall/gran (-): 0 shell + end caps, 1 lifters",
    "id": "atom id of the particle (-)",
    **{k: v.replace("on i", "on the particle") for k, v in list(PAIR_COLUMNS.items())[2:11]},
    "delta": "normal overlap radius - distance to the wall (m)",
}
#: per-atom kinematics dumped at the same steps (`dump custom`): the relative tangential velocity of
#: every contact, which the forces alone hide while it slides (the extractor's fallback then has to
#: carry the speed over from a stick sample of the same contact, and a contact that slides from touch
#: to release has none)
ATOM_COLUMNS = {"id": "atom id (-)", "x": "position x (m)", "y": "position y (m), drum axis",
                "z": "position z (m), up", "vx": "velocity x (m/s)", "vy": "velocity y (m/s)",
                "vz": "velocity z (m/s)", "omegax": "angular velocity x (rad/s)",
                "omegay": "angular velocity y (rad/s)", "omegaz": "angular velocity z (rad/s)",
                "radius": "radius (m): exact, where initial.dump has 6 digits (its 5e-9 m would be 5e-4 of "
                          "a typical overlap rebuilt from the positions)"}
#: the short pair layout, written when the atoms dump is on: the ids and the shear history. The
#: rest of PAIR_COLUMNS follows from the atoms' exact positions and velocities and the contact law
#: (`pygrind.energy.extract.complete_pair_frames`); pair rows are ~3/4 of all contact rows
PAIR_SHEAR_COLUMNS = {k: PAIR_COLUMNS[k] for k in ("id1", "id2", "shx", "shy", "shz")}
N_DUMP_COLUMNS = 12
PAIR_LAYOUTS = ("full", "shear")
#: the wall rows' mesh index of the shell cylinder (shell_wall = 'cylinder'): LIGGGHTS' primitive wall
#: has no local compute, so its rows are rebuilt from the atoms dump
#: (pygrind.energy.extract.rebuild.cylinder_frames); 0 and 1 are the meshes of fix wall/gran
CYLINDER_MESH = 2
#: the atoms dump's columns of the shell cylinder's shear history (shell_wall = 'cylinder'): LIGGGHTS
#: keeps it per atom for each primitive wall (`history_cylK`, one wall per particle type K, world
#: order), non-zero only in the atom's own type's wall; the extractor sums them
def cylinder_history_columns(n_types: int) -> dict[str, str]:
    """{column: meaning} of the cylinder's shear history in the atoms dump, for n_types particle types."""
    return {f"cyl{t}_sh{a}": f"shear history of a type-{t} particle's contact with the shell cylinder, {a} (m)"
            for t in range(1, n_types + 1) for a in "xyz"}


def dump_indices(engine_frame: bool = True) -> tuple[list[int], list[int], list[int]]:
    """1-based compute columns (c_ID[k]) the pair dump (full and short layout) and the wall dump
    write, in dump order: the ids, then fn, ft and the shear history in world order
    (pygrind.engine.frame) or, for decks in their own frame (engine_frame False), as they are."""
    vec = (lambda first: world_order(first)) if engine_frame else (lambda first: [first, first + 1, first + 2])
    body = vec(4) + vec(7) + vec(10) + [13]
    pair = [1, 2] + body
    short = [pair[list(PAIR_COLUMNS).index(k)] for k in PAIR_SHEAR_COLUMNS]
    return pair, short, [1, 3] + body


def atom_dump_columns(engine_frame: bool = True, cylinder_types: int = 0) -> tuple[list[str], list[str]]:
    """(LIGGGHTS column names, ATOM_COLUMNS names) of the atoms dump: every vector in world order
    (engine_frame) or as it is; with cylinder_types > 0 also the per-type walls' shear histories
    (`cylinder_history_columns`), written as LIGGGHTS keeps them, without formulas to evaluate."""
    if engine_frame:
        eng = ["id", *world_columns(""), *world_columns("v"), *world_columns("omega"), "radius"]
    else:
        eng = list(ATOM_COLUMNS)
    names = list(ATOM_COLUMNS)
    for t in range(1, cylinder_types + 1):
        eng += [f"f_history_{CYLINDER_FIX}{t}[{k + 1}]" for k in WORLD_OF_ENGINE]
    names += list(cylinder_history_columns(cylinder_types))
    return eng, names


def sample_every(cfg: MillConfig, derived: MillQuantities, dt: float) -> int:
    """Steps between contact-dump frames: 1 in reference mode, else floor(T_min / (n_s dt))."""
    if cfg.energy.mode == "reference":
        return 1
    t_min = float(derived.contacts.duration[:-1, :].min())
    return max(1, int(math.floor(t_min / (cfg.energy.samples_per_contact * dt) + 1e-9)))


def contact_dump_lines(cfg: MillConfig, derived: MillQuantities, dt: float, steps: dict, every: int | None = None,
                       fifo: bool = True, wall: bool = True, prefix: str = "post/",
                       gravity_m_s2=GRAVITY_M_S2, kinematics: bool | None = None,
                       wall_omega_rad_s: float | None = None, shell: bool = True,
                       pair_layout: str | None = None, engine_frame: bool = True) -> dict:
    """Compute and dump lines for the rotate deck (see module docstring), plus the extractor spec.

    Returns dict(compute_lines, dump_lines, files, columns, spec). `files` are relative to the run
    folder; with fifo=True the runner creates them as FIFOs (os.mkfifo) before starting LIGGGHTS.
    `steps` = stage step counts {settle, rotate} (pygrind.engine.deck.stage_steps); `gravity_m_s2` is
    the world-frame gravity vector (recorded for the extractor's particle accelerations). `kinematics`
    (default cfg.energy.kinematics) adds the per-atom dump (ATOM_COLUMNS) at the same steps;
    `wall_omega_rad_s` is the angular speed of the walls about DRUM_AXIS (default: the drum's,
    derived.omega; 0 for a still wall). `shell`: the deck has the mill's shell (mill.shell_wall: the
    faceted mesh, or the primitive cylinder whose contacts are rebuilt from the atoms dump, which it
    then needs); False for the test decks of pygrind.energy.impact. `pair_layout` = "shear"
    (PAIR_SHEAR_COLUMNS; the default with the atoms dump) or "full" (PAIR_COLUMNS; the default and the
    only choice without it). `engine_frame`: the deck is in the engine frame (pygrind.engine.frame)
    and its vectors are dumped in world order; False for decks in their own frame (impact decks).
    """
    ev = sample_every(cfg, derived, dt) if every is None else int(every)
    if ev < 1:
        raise ValueError(f"every = {ev}; allowed >= 1")
    kin = cfg.energy.kinematics if kinematics is None else kinematics
    layout = ("shear" if kin else "full") if pair_layout is None else pair_layout
    if layout not in PAIR_LAYOUTS or (layout == "shear" and not kin):
        raise ValueError(f"pair_layout = {layout!r}; allowed {PAIR_LAYOUTS} ('shear' needs the atoms dump)")
    cylinder = shell and cfg.mill.shell_wall == "cylinder"
    if cylinder and not (kin and wall):
        raise ValueError("mill.shell_wall = 'cylinder' needs the atoms dump and the wall dump (its contacts "
                         "are rebuilt from the atoms); set energy.kinematics = true")
    pair_idx, short_idx, wall_idx = dump_indices(engine_frame)
    ext = ".fifo" if fifo else ".dump"
    files = {"contacts_pair": f"{prefix}contacts_pair{ext}"}
    compute_lines = [f"compute {PAIR_COMPUTE} all pair/gran/local {KEYWORDS}"]
    ncol = N_DUMP_COLUMNS
    short = layout == "shear"
    cols_p = " ".join(f"c_{PAIR_COMPUTE}[{k}]" for k in (short_idx if short else pair_idx))
    dump_lines = [f"dump dcpair all local {ev} {files['contacts_pair']} {cols_p}"]
    columns = {"contacts_pair": PAIR_SHEAR_COLUMNS if short else PAIR_COLUMNS}
    if wall:
        files["contacts_wall"] = f"{prefix}contacts_wall{ext}"
        compute_lines += [f"compute {WALL_COMPUTE} all wall/gran/local {KEYWORDS}"]
        cols_w = " ".join(f"c_{WALL_COMPUTE}[{k}]" for k in wall_idx)
        dump_lines.append(f"dump dcwall all local {ev} {files['contacts_wall']} {cols_w}")
        columns["contacts_wall"] = WALL_COLUMNS
    n_types = len(derived.type_diameter())
    if kin:
        # binary (the ".bin" suffix): no text formatting in LIGGGHTS, np.frombuffer in the extractor
        files["atoms"] = f"{prefix}atoms{ext}.bin"
        eng, names = atom_dump_columns(engine_frame, n_types if cylinder else 0)
        dump_lines.append(f"dump dcatoms all custom {ev} {files['atoms']} {' '.join(eng)}")
        columns["atoms"] = {k: {**ATOM_COLUMNS, **cylinder_history_columns(n_types)}[k] for k in names}
    settle = int(steps.get("settle", 0))
    rotate = int(steps.get("rotate", 0))
    t_stab = settle * dt + cfg.sim.stabilization_time_s
    omega = float(derived.omega if wall_omega_rad_s is None else wall_omega_rad_s)
    R = derived.geometry.radius_m
    spec = {
        "format": "pygrind-contacts-1", "mode": cfg.energy.mode, "every": ev, "dt_s": dt,
        "fifo": fifo, "files": files, "n_columns": ncol, "pair_layout": layout,
        "columns": {role: list(c) for role, c in columns.items()},
        "first_step": settle, "last_step": settle + rotate,
        "t_stabilization_s": t_stab, "t_record_end_s": (settle + rotate) * dt,
        "samples_per_contact": cfg.energy.samples_per_contact,
        "fifos": list(files.values()) if fifo else [],
        "gravity_m_s2": list(gravity_m_s2),
        "wall_omega_rad_s": omega,
        "wall_axis": list(DRUM_AXIS),
        "wall_velocity_m_s": [0.0, 0.0, 0.0],   # a translation of the walls (test decks)
        # shell_wall = 'facets': the shell (mesh 0) with its surface velocity: LIGGGHTS sets each
        # facet's node velocities tangent to the facet at |W| R, so a cylinder facet moves as a whole
        # like its mid-line
        "shell": ({"mesh": 0, "radius_m": R, "n_facets": shell_facet_count(cfg, derived.geometry)}
                  if shell and not cylinder else None),
        # shell_wall = 'cylinder': LIGGGHTS' primitive wall about the drum axis, radius R; it moves at
        # W_t x r (r the radial vector of the particle's centre) with W_t = wall_omega_by_type[t - 1]
        # about wall_axis (pygrind.engine.deck.cylinder_wall_omega)
        "cylinder": ({"mesh": CYLINDER_MESH, "radius_m": R,
                      "wall_omega_by_type_rad_s": [float(w) for w in
                                                   cylinder_wall_omega(omega, R, derived.type_diameter() / 2)],
                      # per particle type, the atoms dump's three columns of its wall's shear history
                      "history_columns": [list(cylinder_history_columns(n_types))[3 * k:3 * k + 3]
                                          for k in range(n_types)]} if cylinder else None),
    }
    return {"compute_lines": compute_lines, "dump_lines": dump_lines, "files": files,
            "columns": columns, "spec": spec}
