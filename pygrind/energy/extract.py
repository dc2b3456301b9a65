"""Contact dumps of a LIGGGHTS run -> collision events per rock particle -> energy.h5.

    python -m pygrind.energy.extract RUN_DIR

reads RUN_DIR/deck_columns.json ('energy' = the spec of :func:`pygrind.energy.dumps.contact_dump_lines`),
RUN_DIR/config.toml and RUN_DIR/post/initial.dump (id -> type, radius, mass), consumes the contact
dumps (FIFOs or files; one reader thread per file, so two FIFOs cannot block each other) and writes
RUN_DIR/energy.h5 through :class:`pygrind.energy.store.EnergyWriter` (atomic).

Contact episodes. A pair episode is one uninterrupted run of frames in which the pair (id_a < id_b)
is listed. A wall episode is one per (particle, mesh id): when a particle touches several triangles
of one mesh in a frame, the row with the largest overlap carries the episode's time series (it moves
from triangle to triangle as the particle rolls over edges) and the other rows (a second face, e.g.
an end cap and the shell) add their instantaneous dissipation power times the sample interval.
Energies per episode: :mod:`pygrind.energy.reconstruct` (normal damping work, Eq. 3.4; tangential
viscous work; friction work while sliding).

Frames are processed in batches (all complete frames of a read chunk) with vectorised numpy: rows of
the batch plus one carried row per contact still open are sorted by (contact, frame), episodes are
the runs of consecutive frames, and every per-row and per-interval quantity is an array operation.
Only open contacts are kept between batches; completed events wait in a buffer until no open contact
can still produce an earlier start time, then go to disk, so memory does not grow with run length.

End of stream before the expected last step (LIGGGHTS died or was killed): energy.h5 is closed with
complete = False keeping every complete frame's events. Contacts still open at the last frame are
closed there and flagged (`open_at_end` = True; their t_end_s is that frame's time).
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import MillConfig, dump_toml, load_config
from ..derived import Derived, derive
from ..engine.dumpfiles import DumpFormatError, last_frame, stream_parser
from ..errors import UserError
from ..geometry import DRUM_AXIS
from .reconstruct import M_T_FACTOR, Law, discrete_end, fill_slip_speeds, interval_energy, interval_form_discrete, step_dissipation, half_step_speed, hermite_peak, spring_steps, \
    tangential_state
from .store import ALL_EVENT_COLUMNS as EVENT_COLUMNS, KIND_BALL, KIND_ROCK, KIND_WALL, EnergyWriter, size_class_of, sort_events

READ_BYTES = 1 << 21
PIPE_BYTES = 1 << 20   # FIFO capacity asked for (Linux's pipe-max-size for an unprivileged user)
MIN_READ_BYTES = 1 << 16


class ExtractError(UserError):
    """The run folder lacks what the extractor needs, or the dump does not match its column map."""


# ----------------------------------------------------------------------------------------------
# particles and law tables
# ----------------------------------------------------------------------------------------------

@dataclass
class Particles:
    """Particle table from post/initial.dump: arrays indexed by atom id (0 unused)."""
    id: np.ndarray
    type: np.ndarray
    radius_m: np.ndarray
    mass_kg: np.ndarray
    type_by_id: np.ndarray
    mass_by_id: np.ndarray
    radius_by_id: np.ndarray

    @classmethod
    def from_dump(cls, path: str | Path) -> "Particles":
        c = last_frame(path, ("type", "radius", "mass"), ExtractError, "the settle stage did not finish?")
        ids = c["id"].astype(np.int64)
        typ = c["type"].astype(np.int64)
        n = int(ids.max()) + 1
        tb = np.zeros(n, np.int64)
        mb = np.zeros(n)
        tb[ids] = typ
        mb[ids] = c["mass"]
        rb = np.zeros(n)
        rb[ids] = c["radius"]
        return cls(ids, typ, c["radius"], c["mass"], tb, mb, rb)

    def table(self, top_size_m: float, type_ball: int = 1) -> dict[str, np.ndarray]:
        """Rows of /particles (store.PARTICLE_COLUMNS); size_class is the sqrt(2) class below the top size."""
        ball = self.type == type_ball
        return {"id": self.id, "type": self.type, "kind": np.where(ball, KIND_BALL, KIND_ROCK),
                "size_class": np.where(ball, -1, size_class_of(2 * self.radius_m, top_size_m)),
                "diameter_m": 2 * self.radius_m, "mass_kg": self.mass_kg}


@dataclass
class LawTable:
    """Per type pair (flat index (ti-1)*n + tj-1) constants and interval forms for step h."""
    n: int
    kn: np.ndarray
    cn: np.ndarray
    kt: np.ndarray
    ct: np.ndarray
    mu: np.ndarray
    m_star: np.ndarray
    a: np.ndarray
    w: np.ndarray
    Q: np.ndarray        # (n*n, 4, 4) normal, discrete-step form
    Qt: np.ndarray       # (n*n, 4, 4) tangential stick motion (k_t, C_t, m_t = 2/7 m*)

    @classmethod
    def build(cls, derived: Derived, dt: float, every: int) -> "LawTable":
        ct = derived.contacts
        n = ct.n_types
        kn, cn = ct.kn.ravel(), ct.cn.ravel()
        ms = ct.m_star.ravel()
        laws = [Law(float(kn[k]), float(cn[k]), float(ms[k])) for k in range(n * n)]
        Q = np.stack([interval_form_discrete(law, dt, every) for law in laws])
        kt, ctn = ct.kt.ravel(), ct.ct.ravel()
        Qt = np.stack([interval_form_discrete(Law(float(kt[k]), float(max(ctn[k], 1e-300)),
                                                  float(M_T_FACTOR * ms[k])), dt, every) for k in range(n * n)])
        return cls(n, kn, cn, kt, ctn, ct.friction.ravel(), ms,
                   np.array([law.a for law in laws]), np.array([law.omega_d for law in laws]), Q, Qt)


# ----------------------------------------------------------------------------------------------
# contact tracker (one per dump: pair or wall)
# ----------------------------------------------------------------------------------------------

@dataclass
class Episodes:
    """Completed contact episodes (raw, before allocation)."""
    ida: np.ndarray
    idb: np.ndarray          # -1 for wall
    t_start: np.ndarray
    t_end: np.ndarray
    e_n: np.ndarray
    e_t: np.ndarray
    v_imp: np.ndarray
    dmax: np.ndarray
    open_at_end: np.ndarray
    unanchored: np.ndarray


#: floor of the dead zone of the slip test: slip below max(floor, (h omega_d)^2 / 4) of a sample
#: interval's tangential path counts as the trapezoid's error for an oscillation at the contact's
#: own frequency omega_d (3x its relative error (h omega)^2/12), capped at 0.5
SLIP_DEAD_ZONE = 0.05

#: relative tolerance of the check measured v_t (atoms dump) = law v_t (stick rows); the dump's 6
#: digits and the half-step lever arms keep it ~1e-4 on the base case
VT_CHECK_TOL = 0.01
KIN_ROLE = "atoms"      # the per-atom dump's role in the spec (pygrind.energy.dumps.ATOM_COLUMNS)
_ROW_KEYS = ("key", "ida", "idb", "li", "g", "fn", "ft", "sh", "ra", "rw", "delta", "vk0", "vk1", "vkn")


#: a dumped row whose spring is within this fraction of mu|F_n| counts as sliding when the applied
#: tangential force is rebuilt for the particle accelerations (F_n,dump vs F_n,dyn: ~2 %)
APPLIED_SLIP_BAND = 0.03


@dataclass
class DumpRows:
    """The rows of a batch of contact-dump frames, decoded once (layout of pygrind.energy.dumps:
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


def dump_rows(frames, role: str, type_by_id: np.ndarray, n_law_types: int, type_wall: int) -> DumpRows | None:
    """Decode the rows of `frames` of one contact dump (role contacts_pair or contacts_wall); None
    if no frame has rows. Raises ExtractError for an atom id not in initial.dump."""
    full = [f for f in frames if len(f.data)]
    if not full:
        return None
    counts = [len(f.data) for f in full]
    A = np.concatenate([f.data for f in full])
    frame = np.repeat(np.arange(len(full)), counts)
    step = np.repeat(np.array([f.step for f in full], np.int64), counts)
    if role == "contacts_wall":
        ida = A[:, 1].astype(np.int64)
        idb = np.full(len(ida), -1, np.int64)
        mesh = A[:, 0].astype(np.int64)
    else:
        i1, i2 = A[:, 0].astype(np.int64), A[:, 1].astype(np.int64)
        swap = i1 > i2
        ida, idb = np.where(swap, i2, i1), np.where(swap, i1, i2)
        A = A.copy()
        A[:, 2:11] *= np.where(swap, -1.0, 1.0)[:, None]
        mesh = None
    if max(ida.max(initial=0), idb.max(initial=0)) >= len(type_by_id):
        raise ExtractError(f"{role}: atom id {max(ida.max(), idb.max())} not in initial.dump")
    tb = type_by_id
    li = (tb[ida] - 1) * n_law_types + ((type_wall - 1) if mesh is not None else (tb[np.maximum(idb, 0)] - 1))
    return DumpRows(A, frame, step, ida, idb, mesh, li)


def frame_accelerations(frames_by_role: dict, parts: "Particles", laws: "LawTable", gravity_m_s2,
                        type_wall: int, rotation: bool = True) -> tuple:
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
    `rotation=False` for decks integrated with `fix nve` (no rotation): alpha = 0.
    Returns (steps (k,), acc (k, n_ids, 3), alpha (k, n_ids, 3)).
    """
    steps = np.unique(np.concatenate([[f.step for f in fr] for fr in frames_by_role.values()]).astype(np.int64))
    n_ids = len(parts.mass_by_id)
    nb = len(steps) * n_ids
    F = np.zeros((nb, 3))
    T = np.zeros((nb, 3))
    tb, rb = parts.type_by_id, parts.radius_by_id
    for role, frames in frames_by_role.items():
        r = dump_rows(frames, role, tb, laws.n, type_wall)
        if r is None:
            continue
        A, li, ia, ib = r.A, r.li, r.ida, r.idb
        fi = np.searchsorted(steps, r.step)
        wall = r.wall
        fn, ft, sh = A[:, 2:5], A[:, 5:8], A[:, 8:11]
        fnm = np.sqrt((fn ** 2).sum(axis=1))
        ks = laws.kt[li] * np.sqrt((sh ** 2).sum(axis=1))
        slid = ks >= (1 - APPLIED_SLIP_BAND) * laws.mu[li] * fnm
        ft = np.where(slid[:, None], -laws.kt[li][:, None] * sh, ft)
        f = fn + ft
        e = -fn / np.where(fnm > 0, fnm, 1.0)[:, None]
        ext = np.cross(e, ft)           # torque per unit lever arm; the same for both particles of a
        #                                 pair (lever -R_j e, force -ft on j)
        on = [(ia, 1.0)] if wall else [(ia, 1.0), (ib, -1.0)]
        for ids, sg in on:
            b = fi * n_ids + ids
            for c in range(3):
                F[:, c] += np.bincount(b, sg * f[:, c], nb)
                if rotation:
                    T[:, c] += np.bincount(b, rb[ids] * ext[:, c], nb)
    F = F.reshape(len(steps), n_ids, 3)
    T = T.reshape(len(steps), n_ids, 3)
    m = parts.mass_by_id
    inertia = 0.4 * m * rb ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        acc = np.where(m[None, :, None] > 0, F / m[None, :, None], 0.0)
        alpha = np.where(inertia[None, :, None] > 0, T / inertia[None, :, None], 0.0)
    acc += np.asarray(gravity_m_s2, float)[None, None, :]
    return steps, acc, alpha


def _row_ab(field, fi, ida, idb, wa, wb) -> np.ndarray:
    """Per row wa field[fi, ida] + wb field[fi, idb] of a per-frame, per-id field (k, n_ids, 3); the
    b term only where idb >= 0 (idb = -1 is a wall). wa, wb: scalars or per-row arrays."""
    out = np.asarray(wa, float).reshape(-1, 1) * field[fi, ida]
    p = idb >= 0
    out[p] += np.broadcast_to(np.asarray(wb, float), p.shape)[p][:, None] * field[fi[p], idb[p]]
    return out


def relative_acceleration(acc, row_steps, ida, idb, radius_by_id) -> tuple[np.ndarray, np.ndarray]:
    """Per row: a_a - a_b (m/s²) and R_a alpha_a + R_b alpha_b (m/s²; the rotational part of the
    contact point's relative acceleration is that x e); idb = -1 is a wall, taken at rest. Zeros
    without `acc`."""
    z = np.zeros((len(ida), 3))
    if acc is None:
        return z, z.copy()
    steps, A, alpha = acc
    fi = np.searchsorted(steps, row_steps)
    if len(fi) and (fi.max() >= len(steps) or np.any(steps[fi] != row_steps)):
        raise ExtractError("contact rows at a step without particle accelerations")
    ra = _row_ab(A, fi, ida, idb, 1.0, -1.0)
    rw = _row_ab(alpha, fi, ida, idb, radius_by_id[ida], radius_by_id[np.maximum(idb, 0)])
    return ra, rw


def frame_kinematics(frames, parts: "Particles") -> tuple:
    """Positions, velocities and angular velocities of every particle at the sampled steps, from the
    per-atom dump (pygrind.energy.dumps.ATOM_COLUMNS order). Returns (steps (k,), x, v, omega, each
    (k, n_ids, 3)); particles missing from a frame (none should be) stay at zero."""
    frames = [f for f in frames if len(f.data)]
    n_ids = len(parts.mass_by_id)
    steps = np.array([f.step for f in frames], np.int64)
    out = np.zeros((3, len(frames), n_ids, 3))
    for k, f in enumerate(frames):
        ids = f.data[:, 0].astype(np.int64)
        if ids.max(initial=0) >= n_ids:
            raise ExtractError(f"atoms dump: atom id {ids.max()} not in initial.dump")
        out[:, k, ids] = f.data[:, 1:10].reshape(-1, 3, 3).transpose(1, 0, 2)   # x, v, omega
    return steps, out[0], out[1], out[2]


def set_exact_radii(parts: "Particles", ids, radius_m) -> None:
    """Replace the radii read from initial.dump (6 digits) by the atoms dump's doubles, in place (the
    rotate stage does not change them; the trackers share `parts`)."""
    ids = np.asarray(ids).astype(np.int64)
    if ids.max(initial=0) >= len(parts.radius_by_id):
        raise ExtractError(f"atoms dump: atom id {ids.max()} not in initial.dump")
    old = parts.radius_by_id[ids]
    if np.any(np.abs(radius_m - old) > 1e-5 * np.maximum(old, 1e-300)):
        raise ExtractError("atoms dump: radii differ from initial.dump beyond its 6 digits (a different run?)")
    parts.radius_by_id[ids] = radius_m


def complete_pair_frames(frames, kin, parts: "Particles", laws: "LawTable") -> tuple[list, int]:
    """Pair frames of the short layout (pygrind.energy.dumps.PAIR_SHEAR_COLUMNS: id1 id2 shear(3))
    -> frames of the full layout (PAIR_COLUMNS), from the atoms dump at the same steps (`kin`, of
    `frame_kinematics`) and the contact law, as the compute re-evaluates each contact at the end of
    the step (LIGGGHTS 3.8 source):
      d = x_i - x_j, e_n = d/|d|, delta = R_i + R_j - |d|                (pair_gran, surface_model_default.h)
      v_n = (v_i - v_j) . e_n, F_n = k_n delta - C_n v_n, fn = F_n e_n   (normal_model_hooke_stiffness.h)
      v_tr = (v_i - v_j) - v_n e_n + e_n x ((R_i - delta/2) w_i + (R_j - delta/2) w_j)
      ft = -k_t s - C_t v_tr, or -k_t s mu|F_n| / (k_t|s|) where k_t|s| > mu|F_n|   (tangential_model_history.h)
    (v_n and v_tr by `tangential_velocity_parts`, with fn = e_n). The positions and velocities are
    the binary dump's doubles, so fn and delta are exact; s has the text dump's 6 digits, as before.
    Returns (frames, number of frames dropped because the atoms
    dump has no frame at their step: a truncated end)."""
    full = [f for f in frames if len(f.data)]
    if not full:
        return list(frames), 0
    steps, X = kin[0], kin[1]
    have = set(int(s) for s in steps)
    keep = [f for f in full if f.step in have]
    dropped = len([f for f in frames if f.step not in have])
    if not keep:
        return [], dropped
    A = np.concatenate([f.data for f in keep])
    row_steps = np.repeat(np.array([f.step for f in keep], np.int64), [len(f.data) for f in keep])
    fi = np.searchsorted(steps, row_steps)
    i, j = A[:, 0].astype(np.int64), A[:, 1].astype(np.int64)
    n_ids = X.shape[1]
    if max(i.max(initial=0), j.max(initial=0)) >= n_ids:
        raise ExtractError(f"contacts_pair: atom id {max(i.max(), j.max())} not in initial.dump")
    sh = A[:, 2:5]
    d = X[fi, i] - X[fi, j]
    r = np.sqrt((d ** 2).sum(axis=1))
    en = d / np.where(r > 0, r, 1.0)[:, None]
    rad = parts.radius_by_id
    delta = rad[i] + rad[j] - r
    tb = parts.type_by_id
    li = (tb[i] - 1) * laws.n + (tb[j] - 1)
    vk0, vk1, vn = tangential_velocity_parts(kin, row_steps, i, j, en, delta, rad, (0.0, 0.0, 0.0))
    vtr = vk0 - vk1                     # (the sign of fn = e_n is +1)
    Fn = laws.kn[li] * delta - laws.cn[li] * vn
    kt = laws.kt[li]
    ks = kt * np.sqrt((sh ** 2).sum(axis=1))
    fric = laws.mu[li] * np.abs(Fn)
    slide = ks > fric
    scale = np.where(slide, fric / np.where(slide, ks, 1.0), 1.0)
    ft = -(kt * scale)[:, None] * sh - np.where(slide, 0.0, laws.ct[li])[:, None] * vtr
    B = np.concatenate([A[:, :2], Fn[:, None] * en, ft, sh, delta[:, None]], axis=1)
    out, k0 = [], 0
    for f in frames:
        if f.step not in have:
            continue
        k1 = k0 + len(f.data)
        out.append(type(f)(f.step, B[k0:k1] if len(f.data) else np.zeros((0, B.shape[1]))))
        k0 = k1
    return out, dropped


def tangential_velocity_parts(kin, row_steps, ida, idb, fn, delta, radius_by_id, wall_omega_vec,
                              wall_velocity=(0.0, 0.0, 0.0), mesh=None, shell=None):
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
    facet with magnitude |W| R (fix_mesh_surface.cpp, setAngVel). NaN rows without `kin`."""
    n = len(ida)
    if kin is None or not len(kin[0]):
        nan = np.full((n, 3), np.nan)
        return nan, nan.copy(), np.full(n, np.nan)
    steps, X_, V, W = kin
    fi = np.minimum(np.searchsorted(steps, row_steps), len(steps) - 1)
    missing = steps[fi] != row_steps      # (a truncated last frame of the atoms dump): NaN rows
    fnm = np.sqrt((fn ** 2).sum(axis=1))
    eh = fn / np.where(fnm > 0, fnm, 1.0)[:, None]
    wall = idb < 0
    dv = _row_ab(V, fi, ida, idb, 1.0, -1.0)
    Wa = _row_ab(W, fi, ida, idb, radius_by_id[ida] - 0.5 * delta, radius_by_id[np.maximum(idb, 0)] - 0.5 * delta)
    om = np.asarray(wall_omega_vec, float)
    dv[wall] -= np.asarray(wall_velocity, float)[None, :]
    if wall.any() and np.any(om != 0):
        xa = X_[fi, ida]
        cyl = np.zeros(n, bool)
        if shell is not None and mesh is not None:
            ax = om / np.linalg.norm(om)
            cyl = wall & (mesh == shell["mesh"]) & (np.abs(eh @ ax) < 0.5)
        rigid = wall & ~cyl
        dv[rigid] -= np.cross(om[None, :], xa[rigid])
        Wa[rigid] -= (radius_by_id[ida[rigid]] - delta[rigid])[:, None] * om[None, :]
        if cyl.any():   # (the deck's drum axis is y: polar angle atan2(z, x), as in engine.mesh)
            nf = int(shell["n_facets"])
            step_a = 2 * np.pi / nf
            th = np.mod(np.arctan2(xa[cyl, 2], xa[cyl, 0]), 2 * np.pi)
            thm = (np.floor(th / step_a) + 0.5) * step_a
            rm = np.c_[shell["radius_m"] * np.cos(thm), xa[cyl, 1], shell["radius_m"] * np.sin(thm)]
            dv[cyl] -= np.cross(om[None, :], rm)
    vkn = (dv * eh).sum(axis=1)
    vk0 = dv - vkn[:, None] * eh
    vk1 = np.cross(Wa, eh)
    vk0[missing] = np.nan
    vkn[missing] = np.nan
    return vk0, vk1, vkn


def in_step_speed(u, e, ra, delta, kn, cn, m_star, dt):
    """w = approach speed at the step's half-step velocities (the one LIGGGHTS' damping used, m/s).

    Velocity Verlet evaluates the forces with v_{n+1/2} = v_{n+1} - dt a_{n+1} / 2, so with the
    line-of-centres unit vector e (from particle a to b; the force on a is -F_n e) and the relative
    acceleration ra = a_a - a_b at the step, w = u - dt (ra . e) / 2. ra is summed from the dumped
    (full-step) forces; correcting this contact's own damping term gives the factor 1 / (1 - C_n dt / 2m*),
    which makes it the exact binary result (`reconstruct.half_step_speed`) when this is the only
    force. Rows without a direction (F_n = 0, e = 0) take the binary estimate.
    """
    binary = half_step_speed(delta, u, kn, cn, m_star, dt)
    w = u - 0.5 * dt * (ra * e).sum(axis=1) / (1 - cn * dt / (2 * m_star))
    return np.where(np.any(e != 0, axis=1), w, binary)


def _empty_state():
    z = np.zeros(0)
    zi = np.zeros(0, np.int64)
    return {"key": zi, "ida": zi, "idb": zi, "li": zi, "g": zi, "fn": np.zeros((0, 3)), "ft": np.zeros((0, 3)),
            "sh": np.zeros((0, 3)), "ra": np.zeros((0, 3)), "rw": np.zeros((0, 3)), "delta": z,
            "vk0": np.zeros((0, 3)), "vk1": np.zeros((0, 3)), "vkn": z, "u": z, "sign": z, "slip": np.zeros(0, bool), "vt": z, "vv": np.zeros((0, 3)),
            "pvisc": z, "ffric": z, "J": z, "t_start": z, "e_n": z, "e_t": z, "v_imp": z, "dmax": z,
            "unanch": np.zeros(0, bool)}


class ContactTracker:
    """Streams frames of one contact dump into completed episodes (vectorised per batch)."""

    def __init__(self, role: str, parts: Particles, laws: LawTable, every: int, dt: float, first_step: int,
                 type_ball: int = 1, type_wall: int | None = None, wall_omega_vec=(0.0, 0.0, 0.0),
                 wall_velocity=(0.0, 0.0, 0.0), shell: dict | None = None):
        self.role = role
        self.shell = shell                                         # the faceted shell (spec "shell")
        self.wall_omega_vec = np.asarray(wall_omega_vec, float)   # walls' angular velocity (rad/s)
        self.wall_velocity = np.asarray(wall_velocity, float)     # and translation (m/s)
        self.wall = role == "contacts_wall"
        self.p = parts
        self.laws = laws
        self.every = every
        self.dt = dt
        self.h = every * dt
        self.first_step = first_step
        self.type_ball = type_ball
        self.type_wall = laws.n if type_wall is None else type_wall
        self.open = _empty_state()
        self.last_g: int | None = None
        self.n_frames = 0
        self.n_rows = 0
        self.n_unanchored = 0
        self.n_secondary = 0
        self.max_open = 0
        self.n_fallback = 0
        self.n_vt_checked = 0       # stick rows where the atoms dump's v_t was compared with the law's
        self.n_vt_agree = 0         # ... and agreed within VT_CHECK_TOL
        self.check_vt = True        # False where the rows' F_t was itself built from the atoms dump

    # -- rows of a batch -> canonical per-row arrays
    def _rows(self, frames, acc=None, kin=None) -> dict | None:
        d = dump_rows(frames, self.role, self.p.type_by_id, self.laws.n, self.type_wall)
        if d is None:
            return None
        G = np.array([f.step // self.every for f in frames if len(f.data)], np.int64)   # t = G every dt
        g = G[d.frame]
        tb = self.p.type_by_id
        A, ida, idb, mesh, li = d.A, d.ida, d.idb, d.mesh, d.li
        fn, ft, sh, delta = A[:, 2:5], A[:, 5:8], A[:, 8:11], A[:, 11]
        if d.wall:
            keep = tb[ida] != self.type_ball
            key = ida * 64 + mesh
        else:
            keep = ~((tb[ida] == self.type_ball) & (tb[idb] == self.type_ball))
            key = ida * (1 << 31) + idb
        row_steps = d.step
        ra, rw = relative_acceleration(acc, row_steps, ida, idb, self.p.radius_by_id)
        vk0, vk1, vkn = tangential_velocity_parts(kin, row_steps, ida, idb, fn, delta, self.p.radius_by_id,
                                                  self.wall_omega_vec, self.wall_velocity, mesh, self.shell)
        r = {"key": key, "ida": ida, "idb": idb, "li": li, "g": g, "fn": fn, "ft": ft, "sh": sh, "ra": ra,
             "rw": rw, "delta": delta, "vk0": vk0, "vk1": vk1, "vkn": vkn}
        r = {k: v[keep] for k, v in r.items()}
        return r

    def feed(self, frames, acc=None, kin=None) -> Episodes | None:
        """Process a batch of consecutive frames; returns the episodes that ended in it.

        `acc` = (steps, accelerations, angular accelerations (k, n_ids, 3)) of every particle at these
        (`frame_accelerations`); without it the in-step normal force is the binary-contact estimate.
        `kin` = the particles' positions and velocities at these steps (`frame_kinematics`): the
        tangential speed of sliding rows; without it, carried over from the contact's stick samples.
        """
        if not frames:
            return None
        self.n_frames += len(frames)
        G_last = frames[-1].step // self.every
        rows = self._rows(frames, acc, kin)
        n_new = 0 if rows is None else len(rows["key"])
        self.n_rows += n_new
        o = self.open
        no = len(o["key"])
        if n_new == 0 and no == 0:
            self.last_g = G_last
            return None
        L = self.laws
        # ---- assemble carried rows + new rows
        if rows is None:
            rows = {k: v[:0] for k, v in o.items() if k in _ROW_KEYS}
        carried = np.concatenate([np.ones(no, bool), np.zeros(n_new, bool)])
        R = {k: np.concatenate([o[k], rows[k]]) for k in _ROW_KEYS}
        order = np.lexsort((R["g"], R["key"]))
        R = {k: v[order] for k, v in R.items()}
        carried = carried[order]
        cidx = np.where(carried, np.cumsum(carried) - 1, -1)   # index into open state, per carried row
        # carried rows are ordered by key; open state is sorted by key too, so cidx maps back
        o_ord = np.argsort(o["key"], kind="stable")
        cmap = np.full(len(carried), -1)
        cmap[carried] = o_ord[cidx[carried]]
        key, g = R["key"], R["g"]
        n = len(key)
        # ---- secondary wall rows (same key and frame): fold into the primary (largest overlap)
        sec_energy = None
        if self.wall and n > 1:
            same = np.zeros(n, bool)
            same[1:] = (key[1:] == key[:-1]) & (g[1:] == g[:-1])
            if same.any():
                grp = np.cumsum(~same) - 1
                # primary = max delta in each group; carried rows are unique, so groups only have new rows
                ordd = np.lexsort((-R["delta"], grp))
                first = np.ones(n, bool)
                first[1:] = grp[ordd][1:] != grp[ordd][:-1]
                prim_rows = ordd[first]
                sec_rows = ordd[~first]
                law = R["li"][sec_rows]
                fnm = np.linalg.norm(R["fn"][sec_rows], axis=1)
                u_s = (fnm - L.kn[law] * R["delta"][sec_rows]) / L.cn[law]
                _, _, pv, _, _ = tangential_state(fnm, fnm, R["ft"][sec_rows], R["sh"][sec_rows], L.kt[law],
                                                  L.ct[law], L.mu[law])
                e_sec = (L.cn[law] * u_s ** 2 + pv) * self.h
                self.n_secondary += len(sec_rows)
                # primary row index for each group
                prim_of_grp = np.empty(grp.max() + 1, np.int64)
                prim_of_grp[grp[prim_rows]] = prim_rows
                keep = np.zeros(n, bool)
                keep[prim_rows] = True
                acc = np.zeros(n)
                np.add.at(acc, prim_of_grp[grp[sec_rows]], e_sec)
                R = {k: v[keep] for k, v in R.items()}
                carried, cmap = carried[keep], cmap[keep]
                sec_energy = acc[keep]
                key, g = R["key"], R["g"]
                n = len(key)
        # ---- episodes: runs of consecutive frames of the same contact
        start = np.ones(n, bool)
        start[1:] = (key[1:] != key[:-1]) | (g[1:] != g[:-1] + 1)
        seg = np.cumsum(start) - 1
        nseg = int(seg[-1]) + 1
        starts = np.nonzero(start)[0]
        ends = np.append(starts[1:], n) - 1
        li = R["li"]
        kn, cn, kt, ctan, mu = L.kn[li], L.cn[li], L.kt[li], L.ct[li], L.mu[li]
        fnv = R["fn"]
        fnm = np.sqrt((fnv ** 2).sum(axis=1))
        # sign of the normal force: the dump's force vector is the projection on the line of centres,
        # its sign is lost. Of the two candidates u = (±|F_n| - kn δ)/C_n take the one closer to
        # the finite-difference rate of δ within the episode (central where possible); they differ
        # by 2|F_n|/C_n, far more than the difference error unless |F_n| ~ 0, where either is right.
        # (Following the vector's direction instead fails: it can reverse at the first frame of a
        # restarted run while the force stays repulsive.)
        delta = R["delta"]
        t_rows = g * (self.every * self.dt)
        has_prev = ~start
        has_next = np.zeros(n, bool)
        has_next[:-1] = ~start[1:]
        ip = np.where(has_prev, np.arange(n) - 1, np.arange(n))
        inx = np.where(has_next, np.arange(n) + 1, np.arange(n))
        span = t_rows[inx] - t_rows[ip]
        with np.errstate(divide="ignore", invalid="ignore"):
            v_fd = np.where(span > 0, (delta[inx] - delta[ip]) / span, np.nan)
        u_pos = (fnm - kn * delta) / cn
        u_neg = (-fnm - kn * delta) / cn
        sign = np.where(np.isfinite(v_fd) & (np.abs(u_neg - v_fd) < np.abs(u_pos - v_fd)), -1.0, 1.0)
        # with the atoms dump the approach speed is measured, u = -sign (v_a - v_b).fn/|fn|: take the
        # sign it agrees with (the difference of δ over a long interval can pick the wrong one)
        vkn = R["vkn"]
        kin_ok = np.isfinite(vkn) & (fnm > 0)
        sign = np.where(kin_ok, np.where(np.abs(u_neg - vkn) < np.abs(u_pos + vkn), -1.0, 1.0), sign)
        cs = carried[starts]                 # episodes continuing from the previous batch
        Fn = sign * fnm
        u = (Fn - kn * delta) / cn
        # carried rows keep their exact state (u, sign were computed when they were new)
        if carried.any():
            cm = cmap[carried]
            u[carried] = o["u"][cm]
            Fn[carried] = o["sign"][cm] * fnm[carried]
        # ---- normal damping work over sample intervals inside episodes (Eq. 3.4)
        inner = ~start
        ii = np.nonzero(inner)[0]
        e_int = np.zeros(n)
        if len(ii):
            e_int[ii] = interval_energy(L.Q[li[ii]], cn[ii], delta[ii - 1], u[ii - 1], delta[ii], u[ii])
            # data the law cannot join (a wall contact moving to another triangle, a sudden load):
            # fall back to the trapezoid of C_n u² when the fit is negative or exceeds 1.5 x the
            # largest end power times h
            cap = 1.5 * cn[ii] * self.h * np.maximum(u[ii - 1] ** 2, u[ii] ** 2) + 1e-30
            bad = ~((e_int[ii] >= 0) & (e_int[ii] <= cap))
            if bad.any():
                jb = ii[bad]
                e_int[jb] = 0.5 * cn[jb] * self.h * (u[jb - 1] ** 2 + u[jb] ** 2)
                self.n_fallback += int(bad.sum())
        # ---- tangential state per row and work per interval
        # line-of-centres unit vector (from a to b; the normal force on a is -F_n e), 0 where F_n = 0
        with np.errstate(divide="ignore", invalid="ignore"):
            e_all = np.where((Fn != 0)[:, None], -fnv / np.where(Fn != 0, Fn, 1.0)[:, None], 0.0)
        w_n = (half_step_speed(delta, u, kn, cn, L.m_star[li], self.dt) if acc is None else
               in_step_speed(u, e_all, R["ra"], delta, kn, cn, L.m_star[li], self.dt))
        Fn_dyn = kn * delta + cn * w_n
        slip, known, pvisc, vt, ffric = tangential_state(Fn, Fn_dyn, R["ft"], R["sh"], kt, ctan, mu)
        if carried.any():
            cm = cmap[carried]
            slip[carried] = o["slip"][cm]
            vt[carried] = o["vt"][cm]
            pvisc[carried] = o["pvisc"][cm]
            ffric[carried] = o["ffric"][cm]
        dJ = np.zeros(n)
        dJ[ii] = 0.5 * (ffric[ii] + ffric[ii - 1]) * self.h
        J = np.cumsum(dJ)
        J0 = np.zeros(nseg)
        if cs.any():
            J0[cs] = o["J"][cmap[starts[cs]]]
        J = J - J[starts][seg] + J0[seg]
        m_t = M_T_FACTOR * L.m_star[li]
        # rows with a known speed (stick branch in the dump, or a carried estimate) anchor the others
        vt_known = np.where(np.isnan(vt), 0.0, vt)
        slip_eff = slip
        anchor = ~np.isnan(vt)
        speed, unanch, anchor_row = fill_slip_speeds(start, ~anchor, vt_known, J, m_t)
        # measured tangential velocity (atoms dump) for the rows whose speed the force hides
        vk = R["vk0"] - sign[:, None] * R["vk1"]
        fresh_vk = ~carried & np.isfinite(vk[:, 0])       # new rows with a measured v_t
        measured = fresh_vk & ~known
        if measured.any():
            speed = np.where(measured, np.sqrt((vk ** 2).sum(axis=1)), speed)
            unanch = unanch & ~measured
        p_tan = np.where(slip_eff, ffric * speed, pvisc)      # tangential dissipation power (W)
        U = 0.5 * kt * (R["sh"] ** 2).sum(axis=1)              # tangential spring energy (J)
        et_int = np.zeros(n)
        vvec = -(R["ft"] + kt[:, None] * R["sh"]) / np.maximum(ctan, 1e-300)[:, None]   # stick v_t (m/s)
        # check of the kinematics against the law where both give v_t: the stick rows
        chk = fresh_vk & known
        if chk.any() and self.check_vt:
            vref = np.sqrt((vvec[chk] ** 2).sum(axis=1))
            big = vref > 1e-3
            dev = np.sqrt(((vk[chk] - vvec[chk]) ** 2).sum(axis=1))[big] / vref[big]
            self.n_vt_checked += int(big.sum())
            self.n_vt_agree += int((dev <= VT_CHECK_TOL).sum())
        # relative tangential velocity vector per row: exact where the dump took the stick branch, else
        # the carried speed in the direction of the anchoring row's velocity (the spring's direction
        # when there is none: a sliding spring is stretched along the slip)
        if carried.any():
            vvec[carried] = o["vv"][cmap[carried]]       # carried rows: their stored velocity
        shm = np.sqrt((R["sh"] ** 2).sum(axis=1))
        dirn = R["sh"] / np.maximum(shm, 1e-300)[:, None]
        ar = np.maximum(anchor_row, 0)
        va = vvec[ar]
        vam = np.sqrt((va ** 2).sum(axis=1))
        use_anchor = (anchor_row >= 0) & (vam > 0)
        dirn = np.where(use_anchor[:, None], va / np.maximum(vam, 1e-300)[:, None], dirn)
        vv = np.where(known[:, None], vvec, speed[:, None] * dirn)
        vv = np.where(measured[:, None], vk, vv)
        if carried.any():
            vv[carried] = o["vv"][cmap[carried]]
        stick_ok = ~slip_eff & known & ~carried
        vmag = np.sqrt((vv ** 2).sum(axis=1))
        # relative tangential acceleration of the contact point at each sample, from the particles'
        # accelerations (translation and rotation, `frame_accelerations`)
        if acc is not None:
            ac = R["ra"] + np.cross(R["rw"], e_all)
            ac -= (ac * e_all).sum(axis=1)[:, None] * e_all
        else:   # (dumps without the accelerations: finite differences of the sampled velocities)
            with np.errstate(divide="ignore", invalid="ignore"):
                ac = np.where((span > 0)[:, None], (vv[inx] - vv[ip]) / np.where(span > 0, span, 1.0)[:, None], 0.0)
        # viscous power at LIGGGHTS' discrete rate C_t w_n . v_n: the damping force uses the half-step
        # velocity w_n = v_n - dt a_n / 2 (this contact's own damping change solved for) and acts over
        # the drift (w_n + w_{n+1}) / 2 = v_n; ~8 % above C_t v_n² in an impact
        w_half = vv - (0.5 * self.dt / (1 - 0.5 * self.dt * ctan / m_t))[:, None] * ac
        pvv = ctan * (w_half * vv).sum(axis=1)
        # a row in the clipped (slip) branch had no dashpot force in its step: no viscous power there
        # (with measured velocities; the carried-over speeds of the fallback are calibrated without)
        has_kin = bool(np.isfinite(vk[:, 0]).any())
        if has_kin:
            pvv = np.where(slip_eff, 0.0, pvv)
        if len(ii):
            # Slip over each interval from the spring's own bookkeeping, not from the Coulomb test of
            # its end samples (which the estimate of F_n,dyn can blur in a dense flow): in stick the
            # spring takes up all relative motion, s_b = P_b(s_a + ∫v_t dt); what it did not take up
            # is the slip, slipvec = P_b(s_a + ∫v_t dt) - s_b, P_b the projection on the tangent
            # plane at b (LIGGGHTS projects the history every step); ∫v_t dt by the cubic Hermite rule
            # with the contact point's relative acceleration (the trapezoid alone is off by ~20 % of
            # the path over a strongly damped interval).
            h = self.h
            a_, b_ = ii - 1, ii
            e_b = e_all[b_]
            # (- dt²/6 (a_b - a_a): velocity Verlet moves by the half-step velocities, whose sum over
            # the steps differs from the continuous ∫v dt by that telescoped term)
            sp = R["sh"][a_] + 0.5 * h * (vv[a_] + vv[b_]) + (h * h / 12.0 - self.dt ** 2 / 6.0) * (ac[a_] - ac[b_])
            sp -= (sp * e_b).sum(axis=1)[:, None] * e_b
            slipvec = sp - R["sh"][b_]
            slipm = np.sqrt((slipvec ** 2).sum(axis=1))
            path = 0.5 * h * (vmag[a_] + vmag[b_])
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(path > 0, np.clip(slipm / path, 0.0, 1.0), 0.0)
            # below the dead zone z the mismatch is the trapezoid's own error (a stick contact's v_t
            # turns within an impact): stick. Above it the stuck fraction falls to 0 at frac = 1.
            z = np.clip((h * L.w[li[ii]]) ** 2 / 4, SLIP_DEAD_ZONE, 0.5)
            slid = (frac >= z) | slip_eff[a_] | slip_eff[b_]
            f_stick = np.where(frac >= z, (1.0 - frac) / (1.0 - z), 1.0)
            # the steps a+1 .. b of the interval: the trapezoid shifted by half a step
            et_int[ii] = f_stick * (0.5 * (pvv[a_] + pvv[b_]) * h + 0.5 * (pvv[b_] - pvv[a_]) * self.dt)
            # stick at both ends and no slip in between (the spring took up the motion): the
            # tangential motion is the law's damped oscillator, like delta(t) (guard: the estimate no
            # larger than twice the end powers' rectangle)
            m_sk = stick_ok[a_] & stick_ok[b_] & ~slid
            sk = ii[m_sk]
            if len(sk):
                eq = sum(interval_energy(L.Qt[li[sk]], ctan[sk], R["sh"][sk - 1, c], vvec[sk - 1, c],
                                         R["sh"][sk, c], vvec[sk, c]) for c in range(3))
                ok = (eq >= 0) & (eq <= 2 * np.maximum(pvv[sk], pvv[sk - 1]) * h)
                et_int[sk[ok]] = eq[ok]
            # where it slid: the work of the spring force on the relative motion minus the change of
            # its energy, -∫F_s.v_t dt - ΔU = k_t s̄ . slipvec, the friction force times the slip. It
            # covers a steady slide (mu|F_n||v_t| h), a contact that only just reaches the limit (the
            # overshoot, not |v_t| h) and the energy a clipped spring gives up as F_n falls.
            sl = np.nonzero(slid)[0]
            sbar = 0.5 * (R["sh"][a_[sl]] + R["sh"][b_[sl]])
            # LIGGGHTS applies each step's clipped force -k_t s_{k+1} over that step's motion (a
            # right-endpoint sum, not the trapezoid): + k_t (s_b - s_a) . ∫v_t dt (dt / h) / 2
            mot = sp[sl] - R["sh"][a_[sl]]
            mot -= (mot * e_b[sl]).sum(axis=1)[:, None] * e_b[sl]
            et_int[ii[sl]] += kt[ii[sl]] * ((sbar * slipvec[sl]).sum(axis=1) + (0.5 * (self.dt / h) if has_kin else 0.0) * (
                (R["sh"][b_[sl]] - R["sh"][a_[sl]]) * mot).sum(axis=1))
            # (no clipping per interval: the slip term of a stick interval is zero-mean noise; the
            # episode's sum is clipped below)
        # ---- per-episode sums
        e_n = np.bincount(seg, e_int, nseg)
        e_t = np.bincount(seg, et_int, nseg)
        if sec_energy is not None:
            e_n += np.bincount(seg, sec_energy, nseg)
        dmax = np.full(nseg, -np.inf)
        np.maximum.at(dmax, seg, delta)
        pk = ii[(u[ii - 1] > 0) & (u[ii] <= 0)] if len(ii) else ii
        if len(pk):     # the peak between samples (cubic Hermite of the sampled δ, dδ/dt)
            np.maximum.at(dmax, seg[pk], hermite_peak(delta[pk - 1], u[pk - 1], delta[pk], u[pk], self.h))
        seg_unanch = np.bincount(seg, unanch & ~carried, nseg) > 0
        t_row = g * self.every * self.dt
        # ---- starts: carried episodes continue; new ones are extrapolated back to the touch
        t_start = np.empty(nseg)
        v_imp = np.empty(nseg)
        if cs.any():
            cm = cmap[starts[cs]]
            e_n[cs] += o["e_n"][cm]
            e_t[cs] += o["e_t"][cm]
            dmax[cs] = np.maximum(dmax[cs], o["dmax"][cm])
            t_start[cs] = o["t_start"][cm]
            v_imp[cs] = o["v_imp"][cm]
            seg_unanch[cs] |= o["unanch"][cm]
        ns = ~cs
        if ns.any():
            r0 = starts[ns]
            # discrete leapfrog back to the touch (LIGGGHTS' own steps, see reconstruct.discrete_end)
            # plus the first sample's own step
            nb, ed, w_touch, tau = discrete_end(delta[r0], u[r0], kn[r0], cn[r0], L.m_star[li[r0]], self.dt,
                                                self.every + 1, backward=True)
            # contacts present in the stream's first frame began before the recording: nothing to
            # extrapolate (a resting contact would otherwise be run back as a free oscillator)
            pre = g[r0] * self.every <= self.first_step
            nb = np.where(pre, 0, nb)
            ed = np.where(pre, 0.0, ed)
            tau = np.where(pre, 0.0, tau)
            t_start[ns] = t_row[r0] - tau
            v_imp[ns] = np.maximum(w_touch, 0.0)
            e_n[ns] += ed + np.where(pre, 0.0, step_dissipation(delta[r0], u[r0], kn[r0], cn[r0],
                                                                L.m_star[li[r0]], self.dt))
            # tangential work of the contact steps before the first sample and of its own step, in
            # LIGGGHTS' steps like the normal part (the intervals count the steps after each sample):
            # in stick the free tangential oscillator back over those steps plus the own step at the
            # discrete power C_t w.v; sliding, the friction power rising from 0 at the touch
            st0 = stick_ok[r0]
            own = np.where(pre, 0.0, np.where(st0, pvv[r0], p_tan[r0]) * self.dt)
            before, _ = spring_steps(R["sh"][r0], vvec[r0], kt[r0], ctan[r0], m_t[r0], self.dt, nb, backward=True)
            e_t[ns] += own + np.where(st0, before, 0.5 * p_tan[r0] * nb * self.dt)
        # ---- ends: episodes whose last row is before this batch's last frame ended in it
        r1 = ends
        ended = g[r1] < G_last
        t_end = t_row[r1].copy()
        if ended.any():
            re_ = r1[ended]
            na, ed, _, tau = discrete_end(delta[re_], u[re_], kn[re_], cn[re_], L.m_star[li[re_]], self.dt,
                                          self.every + 1, backward=False)
            t_end[ended] += tau
            e_n[ended] += ed
            # ... and the spring energy left when the contact opens is lost with the history
            st1 = stick_ok[re_]
            after, s_end = spring_steps(R["sh"][re_], vvec[re_], kt[re_], ctan[re_], m_t[re_], self.dt, na,
                                        backward=False)
            U_end = 0.5 * kt[re_] * (s_end ** 2).sum(axis=1)
            e_t[ended] += np.where(st1, after + U_end, 0.5 * p_tan[re_] * na * self.dt + U[re_])
        np.maximum(e_n, 0.0, out=e_n)
        np.maximum(e_t, 0.0, out=e_t)
        # ---- new open state: last row of every episode that did not end
        op = ~ended
        ro = r1[op]
        self.open = {
            "key": key[ro], "ida": R["ida"][ro], "idb": R["idb"][ro], "li": li[ro], "g": g[ro],
            "fn": fnv[ro], "ft": R["ft"][ro], "sh": R["sh"][ro], "ra": R["ra"][ro], "rw": R["rw"][ro], "delta": delta[ro], "u": u[ro],
            "vk0": R["vk0"][ro], "vk1": R["vk1"][ro], "vkn": R["vkn"][ro],
            "sign": sign[ro], "slip": slip_eff[ro],
            "vt": np.where(unanch[ro], np.nan, speed[ro]), "vv": vv[ro],
            "pvisc": pvisc[ro], "ffric": ffric[ro], "J": J[ro], "t_start": t_start[op], "e_n": e_n[op],
            "e_t": e_t[op], "v_imp": v_imp[op], "dmax": dmax[op], "unanch": seg_unanch[op],
        }
        self.last_g = G_last
        self.max_open = max(self.max_open, len(self.open["key"]))
        if not ended.any():
            return None
        self.n_unanchored += int(seg_unanch[ended].sum())
        return Episodes(R["ida"][r1[ended]], R["idb"][r1[ended]], t_start[ended], t_end[ended], e_n[ended],
                        e_t[ended], v_imp[ended], dmax[ended], np.zeros(int(ended.sum()), bool),
                        seg_unanch[ended])

    def min_open_start(self) -> float:
        return float(self.open["t_start"].min()) if len(self.open["t_start"]) else np.inf

    def close(self) -> Episodes | None:
        """End of stream: contacts still open end at their last sample, flagged open_at_end."""
        o = self.open
        if not len(o["key"]):
            return None
        t_end = o["g"] * self.every * self.dt
        self.open = _empty_state()
        self.n_unanchored += int(o["unanch"].sum())
        return Episodes(o["ida"], o["idb"], o["t_start"], t_end, o["e_n"], o["e_t"], o["v_imp"], o["dmax"],
                        np.ones(len(t_end), bool), o["unanch"])


# ----------------------------------------------------------------------------------------------
# allocation (§3.3) and buffered, time-ordered writing
# ----------------------------------------------------------------------------------------------

def allocate(ep: Episodes, parts: Particles, ball_share_rock: float, wall_share_rock: float,
             t_stab_s: float, type_ball: int = 1) -> dict[str, np.ndarray]:
    """Event rows for store.EVENT_COLUMNS. §3.3: rock-rock 50/50 (one row per rock), ball-rock
    `ball_share_rock` (0.9) to the rock, rock-wall `wall_share_rock` (documented choice: 1.0, the
    liner does not break). Ball-ball and ball-wall episodes are not stored."""
    wall = ep.idb < 0
    ta = parts.type_by_id[ep.ida]
    tb = np.where(wall, 0, parts.type_by_id[np.maximum(ep.idb, 0)])
    ba, bb = ta == type_ball, tb == type_ball
    pieces = []

    def add(sel, rock, partner, kind, share):
        idx = np.nonzero(sel)[0]
        if len(idx):
            pieces.append((idx, rock[idx], partner[idx], np.full(len(idx), kind, np.int8),
                           np.full(len(idx), share)))

    rr = ~wall & ~ba & ~bb
    add(rr, ep.ida, ep.idb, KIND_ROCK, 0.5)
    add(rr, ep.idb, ep.ida, KIND_ROCK, 0.5)
    add(~wall & ba & ~bb, ep.idb, ep.ida, KIND_BALL, ball_share_rock)
    add(~wall & ~ba & bb, ep.ida, ep.idb, KIND_BALL, ball_share_rock)
    add(wall & ~ba, ep.ida, np.full(len(wall), -1, np.int64), KIND_WALL, wall_share_rock)
    if not pieces:
        return {c: np.zeros(0, dt) for c, dt in EVENT_COLUMNS.items()}
    src = np.concatenate([p[0] for p in pieces])
    rock = np.concatenate([p[1] for p in pieces])
    share = np.concatenate([p[4] for p in pieces])
    energy = share * (ep.e_n[src] + ep.e_t[src])
    out = {"particle_id": rock, "partner_id": np.concatenate([p[2] for p in pieces]),
           "partner_kind": np.concatenate([p[3] for p in pieces]), "t_start_s": ep.t_start[src],
           "t_end_s": ep.t_end[src], "e_normal_J": ep.e_n[src], "e_tangential_J": ep.e_t[src], "share": share,
           "energy_J": energy, "energy_J_per_kg": energy / parts.mass_by_id[rock],
           "v_impact_m_s": ep.v_imp[src], "delta_max_m": ep.dmax[src],
           "stabilized": ep.t_start[src] >= t_stab_s, "open_at_end": ep.open_at_end[src]}
    return out


#: completed events held before they are written regardless of order (`EventBuffer`): the
#: extractor's memory ceiling. A rock resting on the end cap for seconds keeps one contact open, and
#: every event after its start would otherwise wait for it
EVENT_BUFFER_ROWS = 100_000


class EventBuffer:
    """Completed events wait until no open contact can produce an earlier t_start, then are written
    sorted. If contacts stay open very long (resting rocks), the buffer is written anyway once it
    holds `max_rows` rows; an event completed later with a start before the last one written is
    "late": it is held aside (`late`, few: one per long contact) and merged into the table at the
    end (`store.merge_late_events`, chunk by chunk), so the file is time-ordered and the memory does
    not grow with the table."""

    def __init__(self, writer: EnergyWriter | None, max_rows: int = EVENT_BUFFER_ROWS):
        self.w = writer
        self.parts: list[dict] = []
        self.n = 0
        self.max_rows = max_rows
        self.last_written = -np.inf
        self.out_of_order = False
        self.kept: list[dict] = []     # writer None: keep in memory (tests)
        self.late: list[dict] = []     # writer: events older than the last written, merged at the end
        self.n_late = 0

    def add(self, ev: dict) -> None:
        if len(ev["particle_id"]):
            self.parts.append(ev)
            self.n += len(ev["particle_id"])

    def _write(self, ev):
        """Write a batch sorted by t_start_s (in memory without a writer)."""
        if not len(ev["particle_id"]):
            return
        t = ev["t_start_s"]
        if t[0] < self.last_written:
            self.out_of_order = True
        if self.w is None:
            self.last_written = max(self.last_written, float(t[-1]))
            self.kept.append(ev)
            return
        k = int(np.searchsorted(t, self.last_written, side="left"))
        if k:
            self.late.append({c: v[:k] for c, v in ev.items()})
            self.n_late += k
        if k < len(t):
            self.w.append({c: v[k:] for c, v in ev.items()})
            self.last_written = float(t[-1])

    def merge_late(self) -> int:
        """Merge the late events into the writer's table (after the final flush); returns their number."""
        if self.w is None or not self.late:
            return 0
        late = {c: np.concatenate([p[c] for p in self.late]) for c in self.late[0]}
        self.late = []
        return self.w.merge_late(late)

    def flush(self, t_safe: float, force: bool = False) -> None:
        if not self.parts:
            return
        if not force and self.n < min(20_000, self.max_rows // 4) and np.isfinite(t_safe):
            return      # write in batches (HDF5 appends cost per call)
        allr = sort_events({c: np.concatenate([p[c] for p in self.parts]) for c in self.parts[0]})
        if force or self.n > self.max_rows:
            k = len(allr["t_start_s"])
        else:
            k = int(np.searchsorted(allr["t_start_s"], t_safe, side="left"))
        self._write({c: v[:k] for c, v in allr.items()})
        rest = {c: v[k:] for c, v in allr.items()}
        self.parts = [rest] if len(rest["t_start_s"]) else []
        self.n = len(rest["t_start_s"])


# ----------------------------------------------------------------------------------------------
# stream driver
# ----------------------------------------------------------------------------------------------

@dataclass
class ExtractResult:
    path: Path | None
    complete: bool
    n_frames: dict
    n_events: int
    truncated_frames: int
    last_step: int | None
    stats: dict = field(default_factory=dict)
    events: dict | None = None       # in-memory result (writer None)


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (OSError, ValueError):
        return float("nan")


#: chunks read between returns of freed heap memory to the system (`_heap_trimmer`)
TRIM_EVERY_CHUNKS = 128


def _heap_trimmer():
    """glibc's malloc_trim, or None. The extractor frees its arrays every batch, but glibc raises its
    mmap threshold as large blocks are freed (up to 32 MB), after which they come from the heap,
    whose freed pages stay resident. Base case, every-step extraction of 120000 steps: the resident
    memory crept from 212 to 268 MB; with malloc_trim(0) every TRIM_EVERY_CHUNKS chunks it stays
    within 171-186 MB after the first 6000 frames, at a few % of CPU (a fixed MALLOC_MMAP_THRESHOLD_
    of 128 kB did the same at +45 % CPU)."""
    try:
        import ctypes
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None


def _peak_rss_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _reader(path: Path, role: str, q: queue.Queue, stop: threading.Event, want: dict | None = None):
    """Read one dump (file or FIFO) into the queue in pieces of want[role] bytes (READ_BYTES without).

    A FIFO read returns at most the pipe's content; the pieces are gathered to the wanted size so that
    the parser sees many frames per call. The extractor sets want[role] so that a piece of every dump
    holds about CHUNK_FRAMES frames (`chunk_bytes`): with one size for all, a 2 MB piece of the short
    pair dump held ~130-260 frames and one of the atoms dump 18, and the pair frames waiting for their
    atoms frames piled up (2000 frames, 150 MB, late in a 2 s run). The pipe is enlarged to PIPE_BYTES
    (from 64 kB) so that LIGGGHTS blocks less while the extractor works on a batch; root in this
    sandbox gets no more (EPERM for 16 MB).
    """
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            import fcntl
            if hasattr(fcntl, "F_SETPIPE_SZ"):
                try:
                    fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
                except OSError:
                    pass
            eof = False
            while not stop.is_set() and not eof:
                target = int(want.get(role, READ_BYTES)) if want is not None else READ_BYTES
                parts, n = [], 0
                while n < target:
                    b = os.read(fd, target - n)
                    if not b:
                        eof = True
                        break
                    parts.append(b)
                    n += len(b)
                if parts:
                    q.put((role, b"".join(parts)))
        finally:
            os.close(fd)
    except OSError as e:
        q.put((role, e))
    q.put((role, None))


def chunk_bytes(bytes_per_frame: float) -> int:
    """The reader's piece size for a dump of this mean frame size: CHUNK_FRAMES frames, within
    [MIN_READ_BYTES, READ_BYTES]."""
    return int(min(READ_BYTES, max(MIN_READ_BYTES, CHUNK_FRAMES * bytes_per_frame)))


#: frames per tracker batch: batches are cut at fixed steps (multiples of BATCH_FRAMES x every), not
#: where the reader threads happen to be, so that a run's events do not depend on thread timing (an
#: episode that spans a batch boundary is reconstructed slightly differently from one inside a batch:
#: two batchings of the same dumps differed by 0.3 % at the 90th percentile of the per-rock totals)
BATCH_FRAMES = 32
#: frames per reader piece of every dump (`chunk_bytes`)
CHUNK_FRAMES = BATCH_FRAMES


class FrameAligner:
    """Holds parsed frames per dump until every dump has reached their step (the dumps are read by
    separate threads and arrive at different paces) and releases them in batches of `batch_steps`
    (frames with the same step // batch_steps); a dump that has ended holds nothing back."""

    def __init__(self, roles, every: int = 1, batch_frames: int = BATCH_FRAMES):
        self.pending = {r: [] for r in roles}
        self.last = {r: -1 for r in roles}
        self.every = int(every)
        self.batch_steps = int(batch_frames) * self.every

    def add(self, role, frames):
        if frames:
            self.pending[role].extend(frames)
            self.last[role] = frames[-1].step

    def ready(self, done) -> dict:
        """{role: the frames of the batches every unfinished dump has completed}, removed from pending."""
        open_ = [self.last[r] for r in self.pending if r not in done]
        limit = min(open_) if open_ else np.inf
        if open_:   # only whole batches: steps below the start of the batch the slowest dump is in
            limit = ((limit + self.every) // self.batch_steps) * self.batch_steps - 1
        out = {}
        for r, fr in self.pending.items():
            k = 0
            while k < len(fr) and fr[k].step <= limit:
                k += 1
            out[r], self.pending[r] = fr[:k], fr[k:]
        return out


def extract_streams(paths: dict[str, Path], spec: dict, cfg: MillConfig, parts: Particles,
                    writer: EnergyWriter | None, derived: Derived | None = None,
                    progress: bool = False) -> ExtractResult:
    """Consume the contact dumps (files or FIFOs, one thread each) and write events."""
    d = derived or derive(cfg)
    every, dt = int(spec["every"]), float(spec["dt_s"])
    first = int(spec.get("first_step", 0))
    ncol = int(spec.get("n_columns", 12))
    short_pairs = spec.get("pair_layout", "full") == "shear"
    laws = LawTable.build(d, dt, every)
    t_stab = float(spec["t_stabilization_s"])
    # the per-atom kinematics dump (optional: run folders before it, synthetic tests) has no tracker
    kin_role = KIN_ROLE if KIN_ROLE in paths else None
    contact_roles = [r for r in paths if r != kin_role]
    om = float(spec.get("wall_omega_rad_s", 0.0)) * np.asarray(spec.get("wall_axis", DRUM_AXIS), float)
    uw = np.asarray(spec.get("wall_velocity_m_s", (0.0, 0.0, 0.0)), float)
    trackers = {r: ContactTracker(r, parts, laws, every, dt, first, d.type_ball, d.type_wall, om, uw,
                                  spec.get("shell")) for r in contact_roles}
    if short_pairs and not kin_role:
        raise ExtractError("the pair dump has the short layout (ids and shear history), which needs the atoms "
                           "dump (spec files['atoms']) to rebuild its forces and overlaps")
    if short_pairs and "contacts_pair" in trackers:
        trackers["contacts_pair"].check_vt = False     # its F_t is rebuilt from the atoms' v_t
    widths = spec.get("columns", {})
    parsers = {r: stream_parser(p, len(widths[r]) if r in widths else ncol) for r, p in paths.items() if r != kin_role}
    if kin_role:       # binary (*.bin) since pygrind writes it so, text in older run folders
        parsers[kin_role] = stream_parser(paths[kin_role], len(widths[kin_role]), kind="custom")
    buf = EventBuffer(writer)
    q: queue.Queue = queue.Queue(maxsize=8)
    stop = threading.Event()
    want = {r: READ_BYTES for r in paths}     # piece size per dump, set from its frame size as it is read
    seen = {r: [0, 0] for r in paths}         # bytes, frames parsed per dump
    threads = [threading.Thread(target=_reader, args=(Path(p), r, q, stop, want), daemon=True)
               for r, p in paths.items()]
    for t in threads:
        t.start()
    done = set()
    frontier = {r: -np.inf for r in contact_roles}
    aligner = FrameAligner(list(paths), every)
    # dumps written before the wall compute covered every particle (no gravity in the spec) lack the
    # ball-wall forces: their in-step normal force stays the binary estimate
    gravity = spec.get("gravity_m_s2")
    no_atoms = 0        # short-layout pair frames dropped: no atoms frame at their step (truncated end)
    atom_cols = list(widths.get(kin_role, [])) if kin_role else []
    rad_col = atom_cols.index("radius") if "radius" in atom_cols else None
    exact_radii = False

    def release(ready):
        """Feed frames present in every dump to the trackers, one batch (aligner.batch_steps) at a time."""
        groups = sorted({f.step // aligner.batch_steps for fr in ready.values() for f in fr})
        for g in groups:
            release_batch({r: [f for f in fr if f.step // aligner.batch_steps == g] for r, fr in ready.items()})

    def release_batch(batch):
        """Feed one batch of frames to the trackers, with the particles' accelerations."""
        if not any(batch.values()):
            return
        nonlocal no_atoms, exact_radii
        afr = batch.pop(kin_role) if kin_role else None
        if afr and not exact_radii and rad_col is not None:
            set_exact_radii(parts, afr[0].data[:, 0], afr[0].data[:, rad_col])
            exact_radii = True
        kin = frame_kinematics(afr, parts) if kin_role else None
        if short_pairs and "contacts_pair" in batch:
            batch["contacts_pair"], nd = complete_pair_frames(batch["contacts_pair"], kin, parts, laws)
            no_atoms += nd
        acc = None if gravity is None else frame_accelerations(batch, parts, laws, gravity, d.type_wall,
                                                               bool(spec.get("rotation", True)))
        for r, frames in batch.items():
            ep = trackers[r].feed(frames, acc, kin)
            if ep is not None:
                buf.add(allocate(ep, parts, cfg.energy.ball_share_rock, cfg.energy.wall_share_rock, t_stab))
            if frames:
                frontier[r] = frames[-1].step * dt
        safe = min(min(frontier.values()), min(tr.min_open_start() for tr in trackers.values()))
        buf.flush(safe)

    t0 = time.process_time()
    parse_s = track_s = 0.0
    errors = []
    rss_trace = []          # (frames read, resident memory MB): shows that memory does not grow
    trim = _heap_trimmer()
    n_chunks = 0
    try:
        while len(done) < len(paths):
            role, b = q.get()
            if b is None:
                done.add(role)
                continue
            if isinstance(b, Exception):
                errors.append(f"{paths[role]}: {b}")
                continue
            c0 = time.process_time()
            frames = parsers[role].feed(b)
            c1 = time.process_time()
            seen[role][0] += len(b)
            seen[role][1] += len(frames)
            if seen[role][1]:
                want[role] = chunk_bytes(seen[role][0] / seen[role][1])
            aligner.add(role, frames)
            release(aligner.ready(done))
            track_s += time.process_time() - c1
            n_chunks += 1
            if n_chunks & (n_chunks - 1) == 0:       # at 1, 2, 4, 8, ... chunks (before a trim)
                rss_trace.append((sum(tr.n_frames for tr in trackers.values()), _rss_mb()))
            if trim is not None and n_chunks % TRIM_EVERY_CHUNKS == 0:
                trim(0)
            parse_s += c1 - c0
    finally:
        stop.set()
    release(aligner.ready(set(paths)))
    reports = {r: p.close() for r, p in parsers.items()}
    for r, tr in trackers.items():
        ep = tr.close()
        if ep is not None:
            buf.add(allocate(ep, parts, cfg.energy.ball_share_rock, cfg.energy.wall_share_rock, t_stab))
    buf.flush(np.inf, force=True)
    buf.merge_late()
    last_steps = [rep.last_step for rep in reports.values() if rep.last_step is not None]
    last_step = min(last_steps) if last_steps else None
    expected = spec.get("last_step")
    truncated = sum(rep.truncated_frames for rep in reports.values()) + no_atoms
    # the last frame is the last multiple of `every` up to the run's last step
    complete = (not errors and expected is not None and last_step is not None
                and last_step > int(expected) - every and truncated == 0)
    stats = {"cpu_parse_s": parse_s, "cpu_track_s": track_s, "cpu_total_s": time.process_time() - t0,
             "rows": {r: tr.n_rows for r, tr in trackers.items()},
             "unanchored_slip_contacts": sum(tr.n_unanchored for tr in trackers.values()),
             "normal_fit_fallbacks": sum(tr.n_fallback for tr in trackers.values()),
             "vt_check_rows": sum(tr.n_vt_checked for tr in trackers.values()),
             "vt_check_agree_fraction": (sum(tr.n_vt_agree for tr in trackers.values()) /
                                         max(1, sum(tr.n_vt_checked for tr in trackers.values()))),
             "vt_check_agree_by_role": {r: tr.n_vt_agree / tr.n_vt_checked for r, tr in trackers.items()
                                        if tr.n_vt_checked},   # (no pair rows with the short layout)
             "pair_frames_without_atoms": no_atoms,
             "secondary_wall_rows": trackers["contacts_wall"].n_secondary if "contacts_wall" in trackers else 0,
             "late_events_merged": buf.n_late, "errors": errors, "rss_trace_mb": rss_trace,
             "peak_rss_mb": _peak_rss_mb(), "open_contacts_max": max(tr.max_open for tr in trackers.values()),
             "messages": [m for rep in reports.values() for m in rep.messages]}
    events = None
    if writer is None:
        events = ({c: np.concatenate([p[c] for p in buf.kept]) for c in buf.kept[0]} if buf.kept else
                  {c: np.zeros(0, dt_) for c, dt_ in EVENT_COLUMNS.items()})
    return ExtractResult(None, complete, {r: tr.n_frames for r, tr in trackers.items()},
                         buf.n + sum(len(p["particle_id"]) for p in buf.kept) if writer is None else writer.n_events,
                         truncated, last_step, stats, events)


def extract_run(run_dir: str | Path, progress: bool = False) -> ExtractResult:
    """The runner's entry point: RUN_DIR -> RUN_DIR/energy.h5 (see module docstring)."""
    run_dir = Path(run_dir)
    dc = run_dir / "deck_columns.json"
    if not dc.exists():
        raise ExtractError(f"{dc} does not exist: not a pygrind run folder (deck not written)")
    spec = json.loads(dc.read_text()).get("energy") or {}
    if not spec:
        raise ExtractError(f"{dc} has no 'energy' spec: the run was made with energy.mode = 'off'")
    cfg_path = run_dir / "config.toml"
    if not cfg_path.exists():
        raise ExtractError(f"{cfg_path} does not exist (the runner writes the resolved config there)")
    cfg = load_config(cfg_path)
    paths = {r: run_dir / p for r, p in spec["files"].items()}
    for r, p in paths.items():
        if not p.exists():
            raise ExtractError(f"contact dump {p} ({r}) does not exist")
    from ..engine.runner import load_population
    d = derive(cfg, population=load_population(run_dir))   # a regenerated charge (pygrind.grind) has its own
    init = run_dir / "post" / "initial.dump"
    parts = _wait_initial(init, paths)
    attrs = {"engine": "liggghts", "mode": spec.get("mode", cfg.energy.mode), "config_toml": dump_toml(cfg),
             "t_stabilization_s": float(spec["t_stabilization_s"]),
             "t_record_start_s": float(spec["t_stabilization_s"]), "dt_s": float(spec["dt_s"]),
             "sample_every_steps": int(spec["every"]),
             "notes": ("events from LIGGGHTS contact dumps, reconstructed with the linear spring-dashpot law "
                       "(pygrind.energy.reconstruct); open_at_end marks contacts closed at the last frame")}
    w = EnergyWriter(run_dir / "energy.h5", parts.table(cfg.rock.top_size_mm * 1e-3, d.type_ball), attrs)
    try:
        res = extract_streams(paths, spec, cfg, parts, w, d, progress)
    except BaseException:
        w.close(complete=False, t_record_end_s=float(spec.get("t_record_end_s", 0.0)), n_frames=0,
                truncated_frames=0)
        raise
    t_end = (res.last_step or 0) * float(spec["dt_s"])
    path = w.close(complete=res.complete, t_record_end_s=t_end if not res.complete else
                   float(spec["t_record_end_s"]), n_frames=int(max(res.n_frames.values(), default=0)),
                   truncated_frames=int(res.truncated_frames),
                   unanchored_slip_contacts=int(res.stats["unanchored_slip_contacts"]),
                   extract_peak_rss_mb=float(res.stats["peak_rss_mb"]),
                   extract_cpu_s=float(res.stats["cpu_total_s"]),
                   extract_stats=json.dumps({k: v for k, v in res.stats.items()}, default=str))
    res.path = path
    return res


def _wait_initial(init: Path, paths: dict, timeout_s: float = 3600.0) -> Particles:
    """initial.dump is written by the settle deck before the rotate deck opens the FIFOs."""
    t0 = time.time()
    while not init.exists():
        if time.time() - t0 > timeout_s:
            raise ExtractError(f"{init} did not appear within {timeout_s} s")
        time.sleep(0.2)
    return Particles.from_dump(init)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pygrind.energy.extract",
                                 description="LIGGGHTS contact dumps of RUN_DIR -> RUN_DIR/energy.h5")
    ap.add_argument("run_dir")
    a = ap.parse_args(argv)
    try:
        res = extract_run(a.run_dir)
    except (UserError, DumpFormatError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{res.path}: {res.n_events} events, frames {res.n_frames}, complete={res.complete}, "
          f"truncated_frames={res.truncated_frames}, cpu {res.stats['cpu_total_s']:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
