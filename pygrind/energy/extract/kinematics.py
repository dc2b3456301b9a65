"""Kinematics of the sampled steps: the decoded rows of a contact dump, every particle's position,
velocity and angular velocity (the atoms dump), its linear and angular acceleration (summed from the
contact dumps themselves), and per contact row the relative acceleration and the relative tangential
velocity of the contact point."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reconstruct import half_step_speed
from .spec import WALL_ROLE
from .tables import ExtractError, LawTable, Particles
from .vec import (any_nonzero, columns, cross3, divide, dot3, gather, interleave, norm, outer, scale, sub_scaled,
                  take_rows, where_rows)

#: a dumped row whose spring is within this fraction of mu|F_n| counts as sliding when the applied
#: tangential force is rebuilt for the particle accelerations (F_n,dump vs F_n,dyn: ~2 %)
APPLIED_SLIP_BAND = 0.03


@dataclass
class DumpRows:
    """The rows of a batch of contact-dump frames, decoded once (layout of pygrind.engine.dumps:
    id_a id_b fn(3) ft(3) shear(3) delta). Pair rows are put in canonical order, ida < idb, their
    vectors (on a) sign-flipped where swapped; wall rows have idb = -1 and their mesh index."""
    A: np.ndarray            # (rows, 12)
    frame: np.ndarray        # index of each row's frame in the batch's frames with rows
    step: np.ndarray         # LIGGGHTS step of each row
    ida: np.ndarray
    idb: np.ndarray
    mesh: np.ndarray | None  # wall rows: mesh index in fix wall/gran
    li: np.ndarray           # type-pair index into the LawTable

    @property
    def wall(self) -> bool:
        return self.mesh is not None

    @property
    def fn(self) -> np.ndarray:
        """Dumped normal force on a (N), (rows, 3)."""
        return self.A[:, 2:5]

    @property
    def ft(self) -> np.ndarray:
        """Dumped tangential force on a (N), (rows, 3)."""
        return self.A[:, 5:8]

    @property
    def shear(self) -> np.ndarray:
        """Shear history, the tangential spring's displacement (m), (rows, 3)."""
        return self.A[:, 8:11]

    @property
    def delta(self) -> np.ndarray:
        """Normal overlap (m)."""
        return self.A[:, 11]


def dump_rows(frames, role: str, type_by_id: np.ndarray, n_law_types: int, type_wall: int) -> DumpRows | None:
    """Decode the rows of `frames` of one contact dump (role contacts_pair or contacts_wall); None
    if no frame has rows. Raises ExtractError for an atom id not in initial.dump."""
    full = [f for f in frames if len(f.data)]
    if not full:
        return None
    counts = [len(f.data) for f in full]
    data = np.concatenate([f.data for f in full])
    frame = np.repeat(np.arange(len(full)), counts)
    step = np.repeat(np.array([f.step for f in full], np.int64), counts)
    if role == WALL_ROLE:
        ida = data[:, 1].astype(np.int64)
        idb = np.full(len(ida), -1, np.int64)
        mesh = data[:, 0].astype(np.int64)
    else:
        id1, id2 = data[:, 0].astype(np.int64), data[:, 1].astype(np.int64)
        swap = id1 > id2
        ida, idb = np.where(swap, id2, id1), np.where(swap, id1, id2)
        data = data.copy()
        flip = np.where(swap, -1.0, 1.0)
        for c in range(2, 11):
            data[:, c] *= flip
        mesh = None
    if max(ida.max(initial=0), idb.max(initial=0)) >= len(type_by_id):
        raise ExtractError(f"{role}: atom id {max(ida.max(), idb.max())} not in initial.dump")
    type_b = (type_wall - 1) if mesh is not None else (type_by_id[np.maximum(idb, 0)] - 1)
    law = (type_by_id[ida] - 1) * n_law_types + type_b
    return DumpRows(data, frame, step, ida, idb, mesh, law)


@dataclass
class Accelerations:
    """Every particle's acceleration at the sampled steps (`frame_accelerations`)."""
    steps: np.ndarray        # (k,) LIGGGHTS steps
    linear: np.ndarray       # (k, n_ids, 3) m/s²
    angular: np.ndarray      # (k, n_ids, 3) rad/s²


def _applied_contact_forces(rows: DumpRows, laws: LawTable) -> tuple[np.ndarray, np.ndarray]:
    """Per row the force on a that LIGGGHTS applied in the step (N) and e x F_t (N; the torque per
    unit lever arm, the same for both particles of a pair: lever -R_b e, force -F_t on b)."""
    law = rows.li
    fn, ft, shear = (columns(rows.A, c) for c in (2, 5, 8))    # contiguous (views of A are strided)
    fn_mag = norm(fn)
    kt = laws.kt[law]
    spring = kt * norm(shear)
    slid = spring >= (1 - APPLIED_SLIP_BAND) * laws.mu[law] * fn_mag
    ft = where_rows(slid, scale(-kt, shear), ft)
    e_unit = divide(-fn, np.where(fn_mag > 0, fn_mag, 1.0))
    return fn + ft, cross3(e_unit, ft)


def frame_accelerations(frames_by_role: dict, parts: Particles, laws: LawTable, gravity_m_s2,
                        type_wall: int, rotation: bool = True, decoded: dict | None = None) -> Accelerations:
    """Linear and angular acceleration of every particle at the sampled steps, from the contact
    dumps themselves (m/s², rad/s²).

    Every contact of every particle is in the two dumps (both computes are of group all), so the
    net force on particle i at a sampled step is the sum of its contact forces (on id1 of a pair
    row, minus that on id2; on the particle of a wall row) plus m_i g, and the torque the sum of
    R_i e x F_t (e the unit vector from the centre to the contact point, -fn/|fn|; solid sphere
    I = 2/5 m R²). The dump re-evaluates each contact at the end of the step, which for a contact
    that slid in the step adds a viscous term LIGGGHTS did not apply: there the applied tangential
    force is the clipped spring -k_t s (rows with k_t|s| >= (1 - APPLIED_SLIP_BAND) mu|F_n|).
    Not in the dumps: the rolling-friction torque (mu_r R* F_n against up to R mu F_n of the
    tangential force) and the damping change over half a step (second order, ~(C dt / 2m)^2).
    `rotation=False` for decks integrated with `fix nve` (no rotation): alpha = 0. `decoded` (optional):
    role -> the frames' `dump_rows`, decoded once for every user of the batch.
    """
    steps = np.unique(np.concatenate([[f.step for f in fr] for fr in frames_by_role.values()]).astype(np.int64))
    n_ids = len(parts.mass_by_id)
    n_bins = len(steps) * n_ids
    force = np.zeros((3, n_bins))        # component-major: whole rows per component
    torque = np.zeros((3, n_bins))
    radius = parts.radius_by_id
    for role, frames in frames_by_role.items():
        rows = decoded[role] if decoded is not None else dump_rows(frames, role, parts.type_by_id, laws.n, type_wall)
        if rows is None:
            continue
        frame_of_row = np.searchsorted(steps, rows.step)
        f_on_a, e_cross_ft = _applied_contact_forces(rows, laws)
        on = [(rows.ida, 1.0)] if rows.wall else [(rows.ida, 1.0), (rows.idb, -1.0)]
        for ids, sign in on:
            bins = frame_of_row * n_ids + ids
            r_ids = radius[ids]
            for c in range(3):
                force[c] += np.bincount(bins, sign * f_on_a[:, c], n_bins)
                if rotation:
                    torque[c] += np.bincount(bins, r_ids * e_cross_ft[:, c], n_bins)
    force = force.reshape(3, len(steps), n_ids)
    torque = torque.reshape(3, len(steps), n_ids)
    mass = parts.mass_by_id
    inertia = 0.4 * mass * radius ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        acc = np.where(mass > 0, force / mass, 0.0)
        alpha = np.where(inertia > 0, torque / inertia, 0.0)
    acc += np.asarray(gravity_m_s2, float)[:, None, None]
    # back to (k, n_ids, 3), contiguous (the row gathers of `relative_acceleration`)
    return Accelerations(steps, interleave(acc), interleave(alpha))


def _scale_in_place(a: np.ndarray, s) -> None:
    """a *= s[:, None] (s per row or a scalar), column by column."""
    s = np.asarray(s, float)
    for c in range(3):
        a[:, c] *= s


def _row_ab(per_id, frame_of_row, ida, idb, wa, wb) -> np.ndarray:
    """Per row wa per_id[k, ida] + wb per_id[k, idb] of a per-frame, per-id field (k, n_ids, 3); the
    b term only where idb >= 0 (idb = -1 is a wall). wa, wb: scalars or per-row arrays; wa = 1, wb = -1
    give per_id[k, ida] - per_id[k, idb] (the same bits)."""
    k, n_ids = per_id.shape[:2]
    flat = per_id.reshape(k * n_ids, 3)
    base = frame_of_row * n_ids
    out = np.take(flat, base + ida, axis=0)
    if not (np.ndim(wa) == 0 and float(wa) == 1.0):
        _scale_in_place(out, wa)
    pair = idb >= 0
    n_pair = int(np.count_nonzero(pair))
    if n_pair == 0:
        return out
    unit_b = np.ndim(wb) == 0 and float(wb) == -1.0
    if n_pair == len(pair):
        b = np.take(flat, base + idb, axis=0)
        if unit_b:
            out -= b
        else:
            _scale_in_place(b, wb)
            out += b
        return out
    rows = np.flatnonzero(pair)
    b = np.take(flat, base[rows] + idb[rows], axis=0)
    if unit_b:
        out[rows] -= b
    else:
        out[rows] += np.broadcast_to(np.asarray(wb, float), pair.shape)[rows][:, None] * b
    return out


def relative_acceleration(acc, row_steps, ida, idb, radius_by_id) -> tuple[np.ndarray, np.ndarray]:
    """Per row: a_a - a_b (m/s²) and R_a alpha_a + R_b alpha_b (m/s²; the rotational part of the
    contact point's relative acceleration is that x e); idb = -1 is a wall, taken at rest. Zeros
    without `acc` (`frame_accelerations`)."""
    zero = np.zeros((len(ida), 3))
    if acc is None:
        return zero, zero.copy()
    steps = acc.steps
    frame_of_row = np.searchsorted(steps, row_steps)
    if len(frame_of_row) and (frame_of_row.max() >= len(steps) or np.any(steps[frame_of_row] != row_steps)):
        raise ExtractError("contact rows at a step without particle accelerations")
    rel_acc = _row_ab(acc.linear, frame_of_row, ida, idb, 1.0, -1.0)
    rot_acc = _row_ab(acc.angular, frame_of_row, ida, idb, radius_by_id[ida], radius_by_id[np.maximum(idb, 0)])
    return rel_acc, rot_acc


@dataclass
class Kinematics:
    """Every particle's state at the sampled steps, from the atoms dump (`frame_kinematics`)."""
    steps: np.ndarray        # (k,) LIGGGHTS steps
    x: np.ndarray            # (k, n_ids, 3) position (m)
    v: np.ndarray            # (k, n_ids, 3) velocity (m/s)
    omega: np.ndarray        # (k, n_ids, 3) angular velocity (rad/s)
    frame_rows: list | None = None           # per frame the atoms dump's rows (as read)
    row_of: np.ndarray | None = None         # (k, n_ids) each atom's row in its frame's rows (-1: absent)
    history_groups: list | None = None       # per particle type, the dump columns of its cylinder history

    def history_at(self, frame: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """The shell cylinder's shear history (m) of atoms `ids` at kinematics frames `frame`: the
        sum of the per-type columns (zero for the atoms of the other types, and for an atom absent
        from its frame), in the order 0 + h_1 + h_2 + ... (`history_groups` needed)."""
        frame, ids = np.asarray(frame, np.int64), np.asarray(ids, np.int64)
        width = self.frame_rows[0].shape[1] if self.frame_rows else 1
        pos = self.row_of[frame, ids]
        order = np.argsort(frame, kind="stable") if np.any(frame[1:] < frame[:-1]) else None
        by_frame = np.empty((len(ids), width))
        frame_s, pos_s = (frame, pos) if order is None else (frame[order], pos[order])
        bounds = np.searchsorted(frame_s, np.arange(len(self.frame_rows) + 1))
        for k in range(len(self.frame_rows)):       # the rows of each frame: one gather
            if bounds[k + 1] > bounds[k]:
                np.take(self.frame_rows[k], np.maximum(pos_s[bounds[k]:bounds[k + 1]], 0), axis=0,
                        out=by_frame[bounds[k]:bounds[k + 1]])
        rows = by_frame
        if order is not None:
            rows = np.empty_like(by_frame)
            rows[order] = by_frame
        if np.any(pos < 0):
            rows[pos < 0] = 0.0
        out = np.empty((len(ids), 3))
        for c in range(3):
            out[:, c] = sum(rows[:, cols[c]] for cols in self.history_groups)
        return out

    @property
    def history(self) -> np.ndarray | None:
        """The cylinder's shear history of every atom, (k, n_ids, 3) (None without history_groups)."""
        if self.history_groups is None:
            return None
        k, n_ids = self.x.shape[:2]
        frame, ids = np.divmod(np.arange(k * n_ids), n_ids)
        return self.history_at(frame, ids).reshape(k, n_ids, 3)


def frame_kinematics(frames, parts: Particles, history_columns=None, workspace: dict | None = None) -> Kinematics:
    """Positions, velocities and angular velocities of every particle at the sampled steps, from the
    per-atom dump (pygrind.engine.dumps.ATOM_COLUMNS order); particles missing from a frame (none
    should be) stay at zero. `history_columns` (optional): per particle type the three dump columns of
    its cylinder wall's shear history (zero for the atoms of the other types); their sum, every atom's
    history, is then `Kinematics.history_at` the rows that need it (`rebuild.cylinder_rows`), from the
    frames' rows (kept, not copied) and each atom's row in them.

    Each frame's columns 1-9 are scattered once, as whole rows, into one (frames, n_ids, 9) table,
    which is then split into contiguous x, v, omega arrays. `workspace` (optional, a dict the caller
    keeps): that table is reused from call to call (zeroed), instead of a new array whose pages the
    kernel faults in again every batch."""
    frames = [f for f in frames if len(f.data)]
    n_ids = len(parts.mass_by_id)
    steps = np.array([f.step for f in frames], np.int64)
    shape = (len(frames), n_ids, 9)
    table = workspace.get("atom_table") if workspace is not None else None
    if table is not None and table.shape == shape:
        table.fill(0.0)
    else:
        table = np.zeros(shape)
        if workspace is not None:
            workspace["atom_table"] = table
    row_of = np.full(len(frames) * n_ids, -1, np.int64) if history_columns else None
    flat = table.reshape(-1, 9)
    for k, f in enumerate(frames):
        ids = f.data[:, 0].astype(np.int64)
        if ids.max(initial=0) >= n_ids:
            raise ExtractError(f"atoms dump: atom id {ids.max()} not in initial.dump")
        at = ids + k * n_ids
        flat[at] = f.data[:, 1:10]
        if row_of is not None:
            row_of[at] = np.arange(len(ids))
    x, v, omega = (columns(table, c) for c in (0, 3, 6))
    if not history_columns:
        return Kinematics(steps, x, v, omega)
    return Kinematics(steps, x, v, omega, [f.data for f in frames], row_of.reshape(len(frames), n_ids),
                      [list(cols) for cols in history_columns])


def set_exact_radii(parts: Particles, ids, radius_m) -> None:
    """Replace the radii read from initial.dump (6 digits) by the atoms dump's doubles, in place (the
    rotate stage does not change them; the trackers share `parts`)."""
    ids = np.asarray(ids).astype(np.int64)
    if ids.max(initial=0) >= len(parts.radius_by_id):
        raise ExtractError(f"atoms dump: atom id {ids.max()} not in initial.dump")
    old = parts.radius_by_id[ids]
    if np.any(np.abs(radius_m - old) > 1e-5 * np.maximum(old, 1e-300)):
        raise ExtractError("atoms dump: radii differ from initial.dump beyond its 6 digits (a different run?)")
    parts.radius_by_id[ids] = radius_m


@dataclass(frozen=True)
class CylinderWall:
    """The shell cylinder of shell_wall = 'cylinder' (spec "cylinder"): LIGGGHTS' primitive wall about
    `axis` through the origin, radius R, turning for a particle of type t at omega_by_type[t - 1]
    (rad/s, about axis) and moving at that times the radial vector of the particle's centre
    (pygrind.engine.deck.cylinder_wall_omega)."""
    mesh: int
    radius_m: float
    axis: np.ndarray
    omega_by_type: np.ndarray

    @classmethod
    def from_spec(cls, cylinder: dict | None, axis) -> "CylinderWall | None":
        if not cylinder:
            return None
        a = np.asarray(axis, float)
        return cls(int(cylinder["mesh"]), float(cylinder["radius_m"]), a / np.linalg.norm(a),
                   np.asarray(cylinder["wall_omega_by_type_rad_s"], float))

    def radial(self, x: np.ndarray) -> np.ndarray:
        """The radial vectors (m) of points x (rows, 3) from the axis."""
        return sub_scaled(x, x @ self.axis, self.axis)

    def velocity(self, x_centre: np.ndarray, types: np.ndarray) -> np.ndarray:
        """The wall velocity LIGGGHTS uses for particles of `types` centred at x_centre (m/s)."""
        w = outer(self.omega_by_type[np.asarray(types) - 1], self.axis)
        return cross3(w, self.radial(x_centre))


def _shell_rows(wall, mesh, e_hat, omega_vec, shell) -> np.ndarray:
    """Wall rows on the cylinder of the faceted shell: its mesh index, normal radial."""
    on_shell = np.zeros(len(wall), bool)
    if shell is not None and mesh is not None:
        axis = omega_vec / np.linalg.norm(omega_vec)
        on_shell = wall & (mesh == shell["mesh"]) & (np.abs(e_hat @ axis) < 0.5)
    return on_shell


def _subtract_wall_motion(dv, lever_omega, x_a, wall, on_shell, omega_vec, ida, delta, radius_by_id, shell,
                          on_cylinder=None, cylinder: CylinderWall | None = None, type_by_id=None):
    """Take the moving walls' contact-point velocity out of dv and their spin out of the lever term
    (in place): rigid rotation W x x_a, the facet's mid-line velocity on the faceted shell, or the
    cylinder's translation velocity at the particle's centre (LIGGGHTS' primitive wall has no spin)."""
    rigid = wall & ~on_shell
    if on_cylinder is not None and on_cylinder.any():
        rigid &= ~on_cylinder
        cyl = np.flatnonzero(on_cylinder)
        dv[cyl] -= cylinder.velocity(take_rows(x_a, cyl), type_by_id[ida[cyl]])
    rigid = np.flatnonzero(rigid)
    dv[rigid] -= cross3(omega_vec, take_rows(x_a, rigid))
    ida_r = ida[rigid]
    lever_omega[rigid] -= outer(radius_by_id[ida_r] - delta[rigid], omega_vec)
    if on_shell.any():   # (the deck's drum axis is y: polar angle atan2(z, x), as in engine.mesh)
        facet_angle = 2 * np.pi / int(shell["n_facets"])
        theta = np.mod(np.arctan2(x_a[on_shell, 2], x_a[on_shell, 0]), 2 * np.pi)
        theta_mid = (np.floor(theta / facet_angle) + 0.5) * facet_angle
        mid_line = np.c_[shell["radius_m"] * np.cos(theta_mid), x_a[on_shell, 1], shell["radius_m"] * np.sin(theta_mid)]
        dv[on_shell] -= cross3(omega_vec, mid_line)


def tangential_velocity_parts(kin: Kinematics | None, row_steps, ida, idb, fn, delta, radius_by_id,
                              wall_omega_vec, wall_velocity=(0.0, 0.0, 0.0), mesh=None, shell=None,
                              cylinder: CylinderWall | None = None, type_by_id=None):
    """Per row, the relative tangential velocity of the contact point (particle a against b or the
    wall) as vk0 - sign * vk1 (m/s), with sign that of the normal force (the dump's fn vector only
    gives the line of centres up to it): e = -sign fn/|fn| runs from a to b, and
      pair  v_t = P(v_a - v_b) + (c_a w_a + c_b w_b) x e
      wall  v_t = P(v_a - U - W x x_a) + (c_a w_a - (R_a - δ) W) x e   (the walls move with
              U + W x r: W their angular velocity vector about the origin, U a translation;
              the wall's contact point x_a + (R_a - δ) e)
    with the lever arms c = R - δ/2 of LIGGGHTS' surface model (surface_model_default.h) and
    P = 1 - e e^T: the relative velocity of LIGGGHTS' tangential law (end-of-step velocities, like
    the dump's forces). On the cylinder of the shell (`shell` = {mesh, radius_m, n_facets}, rows of
    that mesh index whose normal is radial) the wall moves instead like W x r_m, r_m the facet's
    mid-line at radius R: LIGGGHTS' surface_ang_vel sets the facet's node velocities tangent to the
    facet with magnitude |W| R (fix_mesh_surface.cpp, setAngVel). On the shell cylinder (`cylinder`,
    rows of its mesh index; `type_by_id` gives each particle's type) the wall moves at
    `CylinderWall.velocity` of the particle's centre and has no spin term. Returns (vk0, vk1, vkn =
    the normal component of v_a - v_b along fn/|fn|); NaN rows without `kin`."""
    n = len(ida)
    if kin is None or not len(kin.steps):
        nan = np.full((n, 3), np.nan)
        return nan, nan.copy(), np.full(n, np.nan)
    steps = kin.steps
    frame_of_row = np.minimum(np.searchsorted(steps, row_steps), len(steps) - 1)
    missing = steps[frame_of_row] != row_steps      # (a truncated last frame of the atoms dump): NaN rows
    fn_mag = norm(fn)
    e_hat = divide(fn, np.where(fn_mag > 0, fn_mag, 1.0))
    wall = idb < 0
    dv = _row_ab(kin.v, frame_of_row, ida, idb, 1.0, -1.0)
    lever_omega = _row_ab(kin.omega, frame_of_row, ida, idb, radius_by_id[ida] - 0.5 * delta,
                          radius_by_id[np.maximum(idb, 0)] - 0.5 * delta)
    omega_vec = np.asarray(wall_omega_vec, float)
    wall_velocity = np.asarray(wall_velocity, float)
    if wall.all():
        for c in range(3):
            dv[:, c] -= wall_velocity[c]
    elif wall.any():
        dv[wall] -= wall_velocity[None, :]
    if wall.any() and np.any(omega_vec != 0):
        x_a = gather(kin.x, frame_of_row, ida)
        on_shell = _shell_rows(wall, mesh, e_hat, omega_vec, shell)
        on_cylinder = (wall & (mesh == cylinder.mesh)) if cylinder is not None and mesh is not None else None
        _subtract_wall_motion(dv, lever_omega, x_a, wall, on_shell, omega_vec, ida, delta, radius_by_id, shell,
                              on_cylinder, cylinder, type_by_id)
    vkn = dot3(dv, e_hat)
    vk0 = sub_scaled(dv, vkn, e_hat)
    vk1 = cross3(lever_omega, e_hat)
    if missing.any():
        vk0[missing] = np.nan
        vkn[missing] = np.nan
    return vk0, vk1, vkn


def in_step_speed(u, e, rel_acc, delta, kn, cn, m_star, dt):
    """w = approach speed at the step's half-step velocities (the one LIGGGHTS' damping used, m/s).

    Velocity Verlet evaluates the forces with v_{n+1/2} = v_{n+1} - dt a_{n+1} / 2, so with the
    line-of-centres unit vector e (from particle a to b; the force on a is -F_n e) and the relative
    acceleration rel_acc = a_a - a_b at the step, w = u - dt (rel_acc . e) / 2. rel_acc is summed from
    the dumped (full-step) forces; correcting this contact's own damping term gives the factor
    1 / (1 - C_n dt / 2m*), which makes it the exact binary result (`reconstruct.half_step_speed`)
    when this is the only force. Rows without a direction (F_n = 0, e = 0) take the binary estimate.
    """
    binary = half_step_speed(delta, u, kn, cn, m_star, dt)
    w = u - 0.5 * dt * dot3(rel_acc, e) / (1 - cn * dt / (2 * m_star))
    return np.where(any_nonzero(e), w, binary)
