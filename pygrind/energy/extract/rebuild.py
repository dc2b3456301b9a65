"""Contact rebuild from the atoms dump and the shared contact law (:mod:`pygrind.contact_law`): pair
rows of the short layout (ids and shear history) -> rows of the full layout (forces and overlap), and
the rows of the shell cylinder, which LIGGGHTS' primitive wall does not dump (ids from the overlap,
shear history from the atoms dump)."""
from __future__ import annotations

import numpy as np

from ...contact_law import normal_force, tangential_force
from .kinematics import CylinderWall, Kinematics, tangential_velocity_parts
from .spec import PAIR_ROLE
from .tables import ExtractError, LawTable, Particles
from .vec import divide, gather, norm, sub_scaled


def _rows_at_steps(frames, steps_with_atoms: set):
    """The frames with rows whose step the atoms dump has, their rows stacked, and each row's step;
    plus the number of frames without an atoms frame (a truncated end)."""
    keep = [f for f in frames if len(f.data) and f.step in steps_with_atoms]
    dropped = len([f for f in frames if f.step not in steps_with_atoms])
    if not keep:
        return keep, None, None, dropped
    data = np.concatenate([f.data for f in keep])
    row_steps = np.repeat(np.array([f.step for f in keep], np.int64), [len(f.data) for f in keep])
    return keep, data, row_steps, dropped


def _full_rows(first, second, fn, en, ft, shear, delta) -> np.ndarray:
    """Rows [first, second, fn en (3), ft (3), shear (3), delta] (the dump's full layout), column by column."""
    rows = np.empty((len(delta), 12))
    rows[:, 0] = first
    rows[:, 1] = second
    for c in range(3):
        np.multiply(fn, en[:, c], out=rows[:, 2 + c])
        rows[:, 5 + c] = ft[:, c]
        rows[:, 8 + c] = shear[:, c]
    rows[:, 11] = delta
    return rows


def rebuild_pair_rows(short_rows: np.ndarray, row_steps: np.ndarray, kin: Kinematics, parts: Particles,
                      laws: LawTable) -> np.ndarray:
    """Full-layout rows [id1, id2, fn(3), ft(3), shear(3), delta] of short rows [id1, id2, shear(3)]
    at the steps `row_steps` of `kin` (see `complete_pair_frames`)."""
    frame_of_row = np.searchsorted(kin.steps, row_steps)
    i, j = short_rows[:, 0].astype(np.int64), short_rows[:, 1].astype(np.int64)
    if max(i.max(initial=0), j.max(initial=0)) >= kin.x.shape[1]:
        raise ExtractError(f"{PAIR_ROLE}: atom id {max(i.max(), j.max())} not in initial.dump")
    shear = short_rows[:, 2:5]
    centres = gather(kin.x, frame_of_row, i) - gather(kin.x, frame_of_row, j)
    distance = norm(centres)
    en = divide(centres, np.where(distance > 0, distance, 1.0))
    radius = parts.radius_by_id
    delta = radius[i] + radius[j] - distance
    law = laws.pair_index(parts.type_by_id[i], parts.type_by_id[j])
    vt_trans, vt_rot, vn = tangential_velocity_parts(kin, row_steps, i, j, en, delta, radius, (0.0, 0.0, 0.0))
    vt = vt_trans - vt_rot                     # (the sign of fn = e_n is +1)
    fn = normal_force(laws.kn[law], laws.cn[law], delta, vn)
    ft, _, _ = tangential_force(shear, vt, laws.kt[law], laws.ct[law], laws.mu[law], fn)
    return _full_rows(short_rows[:, 0], short_rows[:, 1], fn, en, ft, shear, delta)


def complete_pair_frames(frames, kin: Kinematics, parts: Particles, laws: LawTable) -> tuple[list, int]:
    """Pair frames of the short layout (pygrind.engine.dumps.PAIR_SHEAR_COLUMNS: id1 id2 shear(3))
    -> frames of the full layout (PAIR_COLUMNS), from the atoms dump at the same steps (`kin`, of
    `frame_kinematics`) and the contact law, as the compute re-evaluates each contact at the end of
    the step (LIGGGHTS 3.8 source):
      d = x_i - x_j, e_n = d/|d|, delta = R_i + R_j - |d|                (pair_gran, surface_model_default.h)
      v_n = (v_i - v_j) . e_n, F_n = k_n delta - C_n v_n, fn = F_n e_n   (normal_model_hooke_stiffness.h)
      v_tr = (v_i - v_j) - v_n e_n + e_n x ((R_i - delta/2) w_i + (R_j - delta/2) w_j)
      ft = -k_t s - C_t v_tr, or -k_t s mu|F_n| / (k_t|s|) where k_t|s| > mu|F_n|   (tangential_model_history.h)
    (v_n and v_tr by `tangential_velocity_parts`, with fn = e_n; F_n and F_t by
    pygrind.contact_law). The positions and velocities are the binary dump's doubles, so fn and
    delta are exact; s has the text dump's 6 digits, as before. Returns (frames, number of frames
    dropped because the atoms dump has no frame at their step: a truncated end)."""
    if not any(len(f.data) for f in frames):
        return list(frames), 0
    have = set(int(s) for s in kin.steps)
    keep, short_rows, row_steps, dropped = _rows_at_steps(frames, have)
    if not keep:
        return [], dropped
    full_rows = rebuild_pair_rows(short_rows, row_steps, kin, parts, laws)
    out, k0 = [], 0
    for f in frames:
        if f.step not in have:
            continue
        k1 = k0 + len(f.data)
        out.append(type(f)(f.step, full_rows[k0:k1] if len(f.data) else np.zeros((0, full_rows.shape[1]))))
        k0 = k1
    return out, dropped


def cylinder_rows(kin: Kinematics, history: np.ndarray, parts: Particles, laws: LawTable, cylinder: CylinderWall,
                  type_wall: int, wall_omega_vec) -> tuple[np.ndarray, np.ndarray]:
    """Full-layout wall rows [mesh, id, fn(3), ft(3), shear(3), delta] of every particle touching the
    shell cylinder at every frame of `kin`, and each row's frame index, as LIGGGHTS' primitive wall
    evaluates the contact at the end of the step (fix_wall_gran.cpp post_force_primitive,
    primitive_wall_definitions.h Cylinder):
      r = radial vector of the centre, delta = R_p + |r| - R (> 0: touching), e_n = -r/|r| (the force on
      the particle points to the axis), the wall moving at W_t x r (CylinderWall.velocity), then the
      normal and tangential laws as for every wall row (`tangential_velocity_parts`, pygrind.contact_law).
    `history`: (frames, n_ids, 3) the cylinder's shear history of every atom (world frame), or None:
    `kin.history_at` the touching atoms."""
    radius = parts.radius_by_id
    k, n_ids = kin.x.shape[:2]
    along = kin.x @ cylinder.axis
    r_vec = sub_scaled(kin.x.reshape(-1, 3), along.reshape(-1), cylinder.axis)
    rho = norm(r_vec).reshape(k, n_ids)
    delta = radius[None, :] + rho - cylinder.radius_m
    frame, ids = np.nonzero((delta > 0) & (radius[None, :] > 0) & (rho > 0))
    if not len(ids):
        return np.zeros((0, 12)), frame
    en = divide(-gather(r_vec.reshape(k, n_ids, 3), frame, ids), rho[frame, ids])
    d = delta[frame, ids]
    steps = kin.steps[frame]
    mesh = np.full(len(ids), cylinder.mesh, np.int64)
    law = laws.pair_index(parts.type_by_id[ids], np.full(len(ids), type_wall))
    vt_trans, vt_rot, vn = tangential_velocity_parts(kin, steps, ids, np.full(len(ids), -1), en, d, radius,
                                                     wall_omega_vec, mesh=mesh, cylinder=cylinder,
                                                     type_by_id=parts.type_by_id)
    vt = vt_trans - vt_rot                     # (the sign of fn = e_n is +1)
    shear = gather(history, frame, ids) if history is not None else kin.history_at(frame, ids)
    fn = normal_force(laws.kn[law], laws.cn[law], d, vn)
    ft, _, _ = tangential_force(shear, vt, laws.kt[law], laws.ct[law], laws.mu[law], fn)
    rows = _full_rows(mesh, ids, fn, en, ft, shear, d)
    return rows, frame


def add_cylinder_frames(wall_frames, atom_frames, kin: Kinematics, history_columns: list[list[int]],
                        parts: Particles, laws: LawTable, cylinder: CylinderWall, type_wall: int,
                        wall_omega_vec) -> list:
    """The wall dump's frames with the shell cylinder's rows (`cylinder_rows`) appended at every step
    the atoms dump has; `history_columns`: per particle type, the atoms dump's three columns of its
    wall's shear history (zero for the atoms of the other types, so their sum is every atom's), summed
    here unless `kin` has them (`frame_kinematics(..., history_columns)`: then only at the touching rows)."""
    n_ids = kin.x.shape[1]
    index = {int(st): k for k, st in enumerate(kin.steps)}
    history = None                  # kin.history_at the rows that touch
    if kin.history_groups is None:
        history = np.zeros((len(kin.steps), n_ids, 3))
        for f in (f for f in atom_frames if len(f.data)):
            history[index[f.step], f.data[:, 0].astype(np.int64)] = sum(f.data[:, cols] for cols in history_columns)
    rows, frame = cylinder_rows(kin, history, parts, laws, cylinder, type_wall, wall_omega_vec)
    bounds = np.searchsorted(frame, np.arange(len(kin.steps) + 1))
    out = []
    for f in wall_frames:
        k = index.get(f.step)
        if k is None:
            out.append(f)
            continue
        mine = rows[bounds[k]:bounds[k + 1]]
        out.append(type(f)(f.step, np.concatenate([f.data.reshape(-1, 12), mine]) if len(f.data) else mine))
    return out
