"""Deck lines for the contact dumps the energy extraction reads, and their column map.

Two computes, `pair/gran/local` and `wall/gran/local` (group all), with the keywords
``id force_normal force_tangential history delta``; LIGGGHTS fills them as id(3) force_normal(3)
force_tangential(3) history(3) delta(1). The full layout writes 12 of the 13:
[id_a, id_b, fn(3), ft(3), shear(3), delta], id_a, id_b the two atom ids (pair) or the mesh index
and the atom id (wall); shear is the tangential history, the shear displacement (m). With the atoms
dump (the default) the pair dump writes only [id_a, id_b, shear(3)] (PAIR_SHEAR_COLUMNS,
"pair_layout" = "shear") and the extractor rebuilds the rest from the contact law; wall rows keep
the full layout.

A third dump, binary `dump custom` (``*.bin``, :class:`pygrind.engine.dumpfiles.BinaryCustomParser`),
holds every atom's position, velocity and angular velocity (ATOM_COLUMNS) at the same steps. Walls
move as U + W x r (`wall_omega_rad_s` about `wall_axis`; `wall_velocity_m_s` for a translated test
wall).

Sampling (cfg.energy.samples_per_contact = n_s): the dumps are written every
``every = max(1, floor(T_min / (n_s dt)))`` steps, T_min the shortest undamped contact duration of
any particle or particle-wall pair (Eq. 3.3), so every contact is sampled at least n_s - 1 times.
Reference mode dumps every step.

What the extractor recovers from these columns, why the layouts are what they are, and their cost
and accuracy: docs/energy.md (the contact dumps)."""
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
