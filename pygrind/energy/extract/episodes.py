"""Episode tracking: the frames of one contact dump -> completed contact episodes with their normal and
tangential work, vectorised per batch.

A batch's rows plus one carried row per contact still open are sorted by (contact, frame); an episode
is a run of consecutive frames of one contact. The steps of `ContactTracker.feed`, in order:
merge with the open contacts, fold secondary wall rows, find the runs, the normal state per row (sign
of F_n, approach speed), the normal work per sample interval (Eq. 3.4), the tangential state and
velocities per row, the tangential work per interval, the sums per episode, the episodes' starts
(extrapolated back to the touch) and ends, and the new open state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...contact_law import M_T_FACTOR, approach_speed, normal_force
from ..bookkeeping import Episodes
from ..reconstruct import (discrete_end, fill_slip_speeds, half_step_speed, hermite_peak, interval_energy, spring_steps,
                           step_dissipation, tangential_state)
from .balance import BalanceBook, rolling_power
from .kinematics import (APPLIED_SLIP_BAND, CylinderWall, dump_rows, in_step_speed, relative_acceleration,
                         tangential_velocity_parts)
from .rows import ContactRows, OpenContacts
from .spec import WALL_ROLE
from .tables import LawConstants, LawTable, Particles
from .vec import columns, cross3, divide, dot3, gather, norm, norm2, scale, sub_scaled, take_rows, where_rows

#: floor of the dead zone of the slip test: slip below max(floor, (h omega_d)^2 / 4) of a sample
#: interval's tangential path counts as the trapezoid's error for an oscillation at the contact's
#: own frequency omega_d (3x its relative error (h omega)^2/12), capped at 0.5
SLIP_DEAD_ZONE = 0.05

#: relative tolerance of the check measured v_t (atoms dump) = law v_t (stick rows); the dump's 6
#: digits and the half-step lever arms keep it ~1e-4 on the base case
VT_CHECK_TOL = 0.01


@dataclass
class Merged:
    """A batch's rows merged with the open contacts' carried rows, sorted by (key, frame)."""
    rows: ContactRows
    carried: np.ndarray              # the row is an open contact's carried last row
    open_index: np.ndarray           # per carried row its index in the open state (-1 for new rows)
    secondary_energy: np.ndarray | None = None   # per row: dissipation of the folded secondary rows (J)


@dataclass
class Runs:
    """The episodes of a merged batch: runs of consecutive frames of the same contact."""
    start: np.ndarray        # the row starts a run
    seg: np.ndarray          # run index of each row
    n_seg: int
    starts: np.ndarray       # first row of each run
    ends: np.ndarray         # last row of each run
    inner: np.ndarray        # rows with a previous row in their run: i1, ending the interval (i0 = i1 - 1, i1)
    prev_row: np.ndarray     # previous row of the run (the row itself at a start)
    next_row: np.ndarray     # next row of the run (the row itself at an end)
    span: np.ndarray         # time between prev_row and next_row (s)
    continued: np.ndarray    # per run: it continues an episode of the previous batch

    @classmethod
    def of(cls, merged: Merged, h: float) -> "Runs":
        key, frame = merged.rows.key, merged.rows.frame
        n = len(key)
        start = np.ones(n, bool)
        start[1:] = (key[1:] != key[:-1]) | (frame[1:] != frame[:-1] + 1)
        seg = np.cumsum(start) - 1
        starts = np.nonzero(start)[0]
        has_next = np.zeros(n, bool)
        has_next[:-1] = ~start[1:]
        prev_row = np.where(~start, np.arange(n) - 1, np.arange(n))
        next_row = np.where(has_next, np.arange(n) + 1, np.arange(n))
        t_rows = frame * h
        return cls(start, seg, int(seg[-1]) + 1, starts, np.append(starts[1:], n) - 1, np.nonzero(~start)[0],
                   prev_row, next_row, t_rows[next_row] - t_rows[prev_row], merged.carried[starts])


@dataclass
class RowLaw(LawConstants):
    """The contact law's constants per row."""
    m_t: np.ndarray          # tangential effective mass M_T_FACTOR m*

    @classmethod
    def of(cls, laws: LawTable, law: np.ndarray) -> "RowLaw":
        return cls(laws.kn[law], laws.cn[law], laws.kt[law], laws.ct[law], laws.mu[law], laws.m_star[law],
                   M_T_FACTOR * laws.m_star[law])


@dataclass
class NormalRows:
    """Normal state per row."""
    fn_mag: np.ndarray       # |F_n| of the dump (N)
    sign: np.ndarray         # sign of F_n chosen for the row (carried rows: re-chosen, not used for F_n)
    fn_signed: np.ndarray    # signed F_n (N)
    u: np.ndarray            # approach speed dδ/dt (m/s)
    e_line: np.ndarray       # (n, 3) line-of-centres unit vector from a to b (0 where F_n = 0)


@dataclass
class TangentialRows:
    """Tangential state per row."""
    slip: np.ndarray         # the row slid in its step
    known: np.ndarray        # the dumped F_t took the stick branch (v_t exact)
    pvisc: np.ndarray        # viscous power of the stick rows (W)
    ffric: np.ndarray        # friction force of the sliding rows (N)
    impulse: np.ndarray      # friction impulse since the episode's start (N s)
    speed: np.ndarray        # |v_t| (m/s): exact, measured, or carried from the anchoring stick row
    unanchored: np.ndarray   # a sliding row with no stick row in its run and no measured v_t
    v_stick: np.ndarray      # (n, 3) v_t of the law's stick branch, -(F_t + k_t s) / C_t (m/s)
    v_tan: np.ndarray        # (n, 3) relative tangential velocity used for the row (m/s)
    v_measured: np.ndarray   # (n, 3) v_t of the atoms dump (NaN without it)
    measured: np.ndarray     # new row whose speed the force hides, measured instead
    p_tan: np.ndarray        # tangential dissipation power (W)
    stick_ok: np.ndarray     # new row in stick with a known v_t
    acc_tan: np.ndarray      # (n, 3) relative tangential acceleration of the contact point (m/s²)
    p_discrete: np.ndarray   # viscous power at LIGGGHTS' discrete rate C_t w . v (W)
    has_kin: bool | np.ndarray   # the batch has measured velocities (select "both": per row, for its kind)


@dataclass
class EpisodeSums:
    """Per run of the batch."""
    e_n: np.ndarray
    e_t: np.ndarray
    dmax: np.ndarray
    unanchored: np.ndarray
    t_start: np.ndarray
    v_imp: np.ndarray
    t_end: np.ndarray | None = None   # set by _end_episodes
    ended: np.ndarray | None = None   # the run's last row is before the batch's last frame: the episode ended
    e_fric: np.ndarray | None = None  # friction part of this batch's tangential work (the energy books)


class ContactTracker:
    """Streams frames of one contact dump into completed episodes (vectorised per batch).

    `select` = "rock": the contacts with a rock (the events); "ball": ball-ball pairs and ball-wall
    contacts (only for the energy books); "both": every contact in one pass (what the extraction
    runs), returning the episodes of the rock contacts and counting only them in its statistics
    (n_rows, n_unanchored, n_fallback, n_vt_*, n_secondary, max_open, min_open_start) while booking
    both kinds, each as the "rock" and the "ball" tracker would book it (every computation is per row
    or per contact, so the two halves come out as from two trackers, bit for bit; one pass saves the
    ~3 ms of fixed cost per batch of a second tracker). `book` (optional) receives the energy totals
    per kind and block (:mod:`.balance`)."""

    def __init__(self, role: str, parts: Particles, laws: LawTable, every: int, dt: float, first_step: int,
                 type_ball: int = 1, type_wall: int | None = None, wall_omega_vec=(0.0, 0.0, 0.0),
                 wall_velocity=(0.0, 0.0, 0.0), shell: dict | None = None, select: str = "rock",
                 book: BalanceBook | None = None, cylinder: CylinderWall | None = None):
        if select not in ("rock", "ball", "both"):
            raise ValueError(f"select = {select!r}; allowed 'rock', 'ball' or 'both'")
        self.role = role
        self.select = select
        self.book = book
        self._first_frame_booked = False
        self.shell = shell                                         # the faceted shell (spec "shell")
        self.cylinder = cylinder                                   # the shell cylinder (spec "cylinder")
        self.wall_omega_vec = np.asarray(wall_omega_vec, float)   # walls' angular velocity (rad/s)
        self.wall_velocity = np.asarray(wall_velocity, float)     # and translation (m/s)
        self.wall = role == WALL_ROLE
        self.p = parts
        self.laws = laws
        self.every = every
        self.dt = dt
        self.h = every * dt
        self.first_step = first_step
        self.type_ball = type_ball
        self.type_wall = laws.n if type_wall is None else type_wall
        self.open = OpenContacts.empty()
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

    def _frame_time(self, frame: np.ndarray) -> np.ndarray:
        """Time of frame numbers (s), (frame every) dt (episode starts and ends)."""
        return frame * self.every * self.dt

    def _rock(self, ida: np.ndarray, idb: np.ndarray) -> np.ndarray:
        """Per row: the contact has a rock (counted in the statistics and the events)."""
        if self.select != "both":
            return np.full(len(ida), self.select == "rock")
        ball_a = self.p.type_by_id[ida] == self.type_ball
        if self.wall:
            return ~ball_a
        return ~(ball_a & (self.p.type_by_id[np.maximum(idb, 0)] == self.type_ball))

    def _labels(self, rock: np.ndarray):
        """(label, rows) of each kind this tracker books: its select and every row, or with select
        "both" the rock rows ("rock") and then the others ("ball")."""
        if self.select != "both":
            return [(self.select, slice(None))]
        return [("rock", np.flatnonzero(rock)), ("ball", np.flatnonzero(~rock))]

    # -- rows of a batch -> canonical per-row arrays
    def _rows(self, frames, acc=None, kin=None, decoded=False) -> ContactRows | None:
        if decoded is False:       # (None: decoded, no rows)
            decoded = dump_rows(frames, self.role, self.p.type_by_id, self.laws.n, self.type_wall)
        if decoded is None:
            return None
        frame_no = np.array([f.step // self.every for f in frames if len(f.data)], np.int64)
        types = self.p.type_by_id
        ida, idb, mesh = decoded.ida, decoded.idb, decoded.mesh
        if decoded.wall:
            only_balls = types[ida] == self.type_ball
            key = ida * 64 + mesh
        else:
            only_balls = (types[ida] == self.type_ball) & (types[idb] == self.type_ball)
            key = ida * (1 << 31) + idb
        # select "both": every row (views; the merge with the open contacts copies them)
        keep = (np.flatnonzero(only_balls if self.select == "ball" else ~only_balls) if self.select != "both"
                else slice(None))
        # the tracker's rows only (the per-row kinematics are row-wise: the same values as for all rows)
        ida, idb, key, step = ida[keep], idb[keep], key[keep], decoded.step[keep]
        mesh = None if mesh is None else mesh[keep]
        A = take_rows(decoded.A, keep) if self.select != "both" else decoded.A
        fn, ft, shear = (columns(A, c) for c in (2, 5, 8))
        delta = A[:, 11].copy()
        rel_acc, rot_acc = relative_acceleration(acc, step, ida, idb, self.p.radius_by_id)
        vt_trans, vt_rot, vn_meas = tangential_velocity_parts(
            kin, step, ida, idb, fn, delta, self.p.radius_by_id, self.wall_omega_vec, self.wall_velocity, mesh,
            self.shell, self.cylinder, self.p.type_by_id)
        return ContactRows(key, ida, idb, decoded.li[keep], frame_no[decoded.frame[keep]], fn, ft, shear, rel_acc,
                           rot_acc, delta, vt_trans, vt_rot, vn_meas)

    def feed(self, frames, acc=None, kin=None, decoded=False) -> Episodes | None:
        """Process a batch of consecutive frames; returns the episodes that ended in it.

        `acc` = the accelerations of every particle at these steps (`frame_accelerations`); without
        it the in-step normal force is the binary-contact estimate. `kin` = the particles' positions
        and velocities at these steps (`frame_kinematics`): the tangential speed of sliding rows;
        without it, carried over from the contact's stick samples. `decoded` (optional): the frames'
        `dump_rows`, decoded once for every tracker of the batch.
        """
        if not frames:
            return None
        self.n_frames += len(frames)
        last_frame = frames[-1].step // self.every
        new = self._rows(frames, acc, kin, decoded)
        n_new = 0 if new is None else len(new)
        self.n_rows += n_new if new is None or self.select != "both" else int(self._rock(new.ida, new.idb).sum())
        if n_new == 0 and self.open.n == 0:
            self.last_g = last_frame
            self._book_elastic(None, frames)
            return None
        merged = self._merge_with_open(new)
        if self.wall and len(merged.rows) > 1:
            merged = self._fold_secondary_wall_rows(merged)
        runs = Runs.of(merged, self.h)
        law = RowLaw.of(self.laws, merged.rows.law)
        normal = self._normal_rows(merged, runs, law)
        e_normal_rows = self._normal_interval_work(merged, runs, normal, law)
        tang = self._tangential_rows(merged, runs, normal, law, acc)
        e_tangential_rows, e_friction_rows = self._tangential_interval_work(merged.rows, runs, normal, tang, law)
        sums = self._episode_sums(merged, runs, normal, tang, e_normal_rows, e_tangential_rows)
        sums.e_fric = np.bincount(runs.seg, e_friction_rows, runs.n_seg)
        self._start_episodes(merged, runs, normal, tang, law, sums)
        self._end_episodes(merged.rows, runs, normal, tang, law, sums, last_frame)
        if self.book is not None:
            self._book(merged, runs, normal, law, sums, kin, frames)
        self._keep_open(merged.rows, runs, normal, tang, sums)
        self.last_g = last_frame
        self.max_open = max(self.max_open, int(self._rock(self.open.rows.ida, self.open.rows.idb).sum()))
        ended = sums.ended
        if self.select == "both":      # the events: rock contacts only
            ended = ended & self._rock(merged.rows.ida[runs.ends], merged.rows.idb[runs.ends])
        if not ended.any():
            return None
        self.n_unanchored += int(sums.unanchored[ended].sum())
        last = runs.ends[ended]
        return Episodes(merged.rows.ida[last], merged.rows.idb[last], sums.t_start[ended], sums.t_end[ended],
                        sums.e_n[ended], sums.e_t[ended], sums.v_imp[ended], sums.dmax[ended],
                        np.zeros(int(ended.sum()), bool), sums.unanchored[ended])

    # ---- merge and fold
    def _merge_with_open(self, new: ContactRows | None) -> Merged:
        """New rows plus the open contacts' last rows, sorted by (key, frame)."""
        held = self.open
        n_open = held.n
        if new is None:
            new = held.rows.take(slice(0, 0))
        carried = np.concatenate([np.ones(n_open, bool), np.zeros(len(new), bool)])
        rows = ContactRows.concat(held.rows, new)
        order = np.lexsort((rows.frame, rows.key))
        rows = rows.take(order)
        carried = carried[order]
        # carried rows come out ordered by key; so does the open state sorted by key: map them back
        rank = np.where(carried, np.cumsum(carried) - 1, -1)
        by_key = np.argsort(held.rows.key, kind="stable")
        open_index = np.full(len(carried), -1)
        open_index[carried] = by_key[rank[carried]]
        return Merged(rows, carried, open_index)

    def _fold_secondary_wall_rows(self, merged: Merged) -> Merged:
        """Rows of one wall contact in one frame (a second face of the same mesh): the row with the
        largest overlap stays, the others add their instantaneous dissipation power times h."""
        rows, n = merged.rows, len(merged.rows)
        same = np.zeros(n, bool)
        same[1:] = (rows.key[1:] == rows.key[:-1]) & (rows.frame[1:] == rows.frame[:-1])
        if not same.any():
            return merged
        group = np.cumsum(~same) - 1
        # primary = max delta in each group; carried rows are unique, so groups only have new rows
        by_delta = np.lexsort((-rows.delta, group))
        first = np.ones(n, bool)
        first[1:] = group[by_delta][1:] != group[by_delta][:-1]
        primary, secondary = by_delta[first], by_delta[~first]
        law = RowLaw.of(self.laws, rows.law[secondary])
        fn_mag = np.linalg.norm(rows.fn[secondary], axis=1)
        u_sec = approach_speed(fn_mag, rows.delta[secondary], law.kn, law.cn)
        _, _, p_visc, _, _ = tangential_state(fn_mag, fn_mag, rows.ft[secondary], rows.shear[secondary], law.kt,
                                              law.ct, law.mu)
        e_sec = (law.cn * u_sec ** 2 + p_visc) * self.h
        self.n_secondary += int(self._rock(rows.ida[secondary], rows.idb[secondary]).sum())
        primary_of_group = np.empty(group.max() + 1, np.int64)
        primary_of_group[group[primary]] = primary
        keep = np.zeros(n, bool)
        keep[primary] = True
        energy = np.zeros(n)
        np.add.at(energy, primary_of_group[group[secondary]], e_sec)
        return Merged(rows.take(keep), merged.carried[keep], merged.open_index[keep], energy[keep])

    # ---- normal direction
    def _normal_rows(self, merged: Merged, runs: Runs, law: RowLaw) -> NormalRows:
        """Sign of F_n and the approach speed per row.

        The dump's force vector is the projection on the line of centres, its sign is lost. Of the
        two candidates u = (±|F_n| - kn δ)/C_n take the one closer to the finite-difference rate of δ
        within the episode (central where possible); they differ by 2|F_n|/C_n, far more than the
        difference error unless |F_n| ~ 0, where either is right. (Following the vector's direction
        instead fails: it can reverse at the first frame of a restarted run while the force stays
        repulsive.) With the atoms dump the approach speed is measured, u = -sign (v_a - v_b).fn/|fn|:
        take the sign it agrees with (the difference of δ over a long interval can pick the wrong one).
        Carried rows keep their exact state (u, sign were computed when they were new).
        """
        rows, carried, held = merged.rows, merged.carried, self.open
        fn_mag = norm(rows.fn)
        delta, span = rows.delta, runs.span
        with np.errstate(divide="ignore", invalid="ignore"):
            v_fd = np.where(span > 0, (delta[runs.next_row] - delta[runs.prev_row]) / span, np.nan)
        u_pos = approach_speed(fn_mag, delta, law.kn, law.cn)
        u_neg = approach_speed(-fn_mag, delta, law.kn, law.cn)
        sign = np.where(np.isfinite(v_fd) & (np.abs(u_neg - v_fd) < np.abs(u_pos - v_fd)), -1.0, 1.0)
        kin_ok = np.isfinite(rows.vn_meas) & (fn_mag > 0)
        sign = np.where(kin_ok, np.where(np.abs(u_neg - rows.vn_meas) < np.abs(u_pos + rows.vn_meas), -1.0, 1.0), sign)
        fn_signed = sign * fn_mag
        u = approach_speed(fn_signed, delta, law.kn, law.cn)
        if carried.any():
            held_row = merged.open_index[carried]
            u[carried] = held.u[held_row]
            fn_signed[carried] = held.sign[held_row] * fn_mag[carried]
        nonzero = fn_signed != 0
        with np.errstate(divide="ignore", invalid="ignore"):
            e_line = where_rows(nonzero, divide(-rows.fn, np.where(nonzero, fn_signed, 1.0)), 0.0)
        return NormalRows(fn_mag, sign, fn_signed, u, e_line)

    def _normal_interval_work(self, merged: Merged, runs: Runs, normal: NormalRows, law: RowLaw) -> np.ndarray:
        """Normal damping work per row's preceding sample interval (Eq. 3.4, the law's discrete form).

        Data the law cannot join (a wall contact moving to another triangle, a sudden load) falls
        back to the trapezoid of C_n u² when the fit is negative or exceeds 1.5 x the largest end
        power times h."""
        i1 = runs.inner
        delta, u, cn = merged.rows.delta, normal.u, law.cn
        work = np.zeros(len(delta))
        if not len(i1):
            return work
        work[i1] = interval_energy(self.laws.Q, cn[i1], delta[i1 - 1], u[i1 - 1], delta[i1], u[i1],
                                   law=merged.rows.law[i1])
        cap = 1.5 * cn[i1] * self.h * np.maximum(u[i1 - 1] ** 2, u[i1] ** 2) + 1e-30
        bad = ~((work[i1] >= 0) & (work[i1] <= cap))
        if bad.any():
            jb = i1[bad]
            work[jb] = 0.5 * cn[jb] * self.h * (u[jb - 1] ** 2 + u[jb] ** 2)
            self.n_fallback += int(self._rock(merged.rows.ida[jb], merged.rows.idb[jb]).sum())
        return work

    # ---- tangential direction
    def _slip_state(self, merged: Merged, runs: Runs, normal: NormalRows, law: RowLaw, acc):
        """(slip, known, viscous power, |v_t| or NaN, friction force, friction impulse) per row, the
        slip test against the in-step normal force (carried rows: their stored state)."""
        rows, carried, held = merged.rows, merged.carried, self.open
        if acc is None:
            w_n = half_step_speed(rows.delta, normal.u, law.kn, law.cn, law.m_star, self.dt)
        else:
            w_n = in_step_speed(normal.u, normal.e_line, rows.rel_acc, rows.delta, law.kn, law.cn, law.m_star, self.dt)
        fn_dyn = normal_force(law.kn, law.cn, rows.delta, -w_n)
        slip, known, pvisc, vt, ffric = tangential_state(normal.fn_signed, fn_dyn, rows.ft, rows.shear, law.kt,
                                                         law.ct, law.mu)
        if carried.any():
            held_row = merged.open_index[carried]
            slip[carried] = held.slip[held_row]
            vt[carried] = held.vt[held_row]
            pvisc[carried] = held.pvisc[held_row]
            ffric[carried] = held.ffric[held_row]
        i1 = runs.inner
        d_impulse = np.zeros(len(rows))
        d_impulse[i1] = 0.5 * (ffric[i1] + ffric[i1 - 1]) * self.h
        impulse = np.cumsum(d_impulse)
        impulse0 = np.zeros(runs.n_seg)
        cont = runs.continued
        if cont.any():
            impulse0[cont] = held.J[merged.open_index[runs.starts[cont]]]
        impulse = impulse - impulse[runs.starts][runs.seg] + impulse0[runs.seg]
        return slip, known, pvisc, vt, ffric, impulse

    def _check_vt(self, v_measured, v_stick, rows_checked) -> None:
        """Count the stick rows where the atoms dump's v_t agrees with the law's (VT_CHECK_TOL)."""
        if not (rows_checked.any() and self.check_vt):
            return
        checked = np.flatnonzero(rows_checked)
        v_ref = take_rows(v_stick, checked)
        vref = norm(v_ref)
        big = vref > 1e-3
        dev = norm(take_rows(v_measured, checked) - v_ref)[big] / vref[big]
        self.n_vt_checked += int(big.sum())
        self.n_vt_agree += int((dev <= VT_CHECK_TOL).sum())

    def _tangential_velocity(self, merged: Merged, known, speed, anchor_row, measured, v_measured, law: RowLaw):
        """(v_stick, v_tan) per row: the law's stick-branch v_t, and the relative tangential velocity
        vector used: exact where the dump took the stick branch, measured where the atoms dump has
        it, else the speed in the direction of the anchoring row's velocity (the spring's direction
        when there is none: a sliding spring is stretched along the slip); carried rows their stored one."""
        rows, carried = merged.rows, merged.carried
        v_stick = divide(-(rows.ft + scale(law.kt, rows.shear)), np.where(law.ct > 0, law.ct, np.inf))   # C_t = 0: 0
        self._check_vt(v_measured, v_stick, ~carried & np.isfinite(v_measured[:, 0]) & known &
                       self._rock(rows.ida, rows.idb))
        held = np.flatnonzero(carried)
        if len(held):
            held_vv = take_rows(self.open.vv, merged.open_index[held])
            v_stick[held] = held_vv
        shear_mag = norm(rows.shear)
        direction = divide(rows.shear, np.maximum(shear_mag, 1e-300))
        v_anchor = take_rows(v_stick, np.maximum(anchor_row, 0))
        v_anchor_mag = norm(v_anchor)
        use_anchor = (anchor_row >= 0) & (v_anchor_mag > 0)
        direction = where_rows(use_anchor, divide(v_anchor, np.maximum(v_anchor_mag, 1e-300)), direction)
        v_tan = where_rows(known, v_stick, scale(speed, direction))
        v_tan = where_rows(measured, v_measured, v_tan)
        if len(held):
            v_tan[held] = held_vv
        return v_stick, v_tan

    def _discrete_viscous_power(self, rows: ContactRows, runs: Runs, normal: NormalRows, law: RowLaw, acc,
                                v_tan, slip, has_kin):
        """(relative tangential acceleration of the contact point, viscous power per row).

        The acceleration comes from the particles' accelerations (translation and rotation,
        `frame_accelerations`), or without them from finite differences of the sampled velocities.
        The power is at LIGGGHTS' discrete rate C_t w_n . v_n: the damping force uses the half-step
        velocity w_n = v_n - dt a_n / 2 (this contact's own damping change solved for) and acts over
        the drift (w_n + w_{n+1}) / 2 = v_n; ~8 % above C_t v_n² in an impact. A row in the clipped
        (slip) branch had no dashpot force in its step: no viscous power there (with measured
        velocities; the carried-over speeds of the fallback are calibrated without)."""
        if acc is not None:
            e_line = normal.e_line
            acc_tan = rows.rel_acc + cross3(rows.rot_acc, e_line)
            acc_tan = sub_scaled(acc_tan, dot3(acc_tan, e_line), e_line)
        else:
            span = runs.span
            with np.errstate(divide="ignore", invalid="ignore"):
                acc_tan = where_rows(span > 0, divide(take_rows(v_tan, runs.next_row) - take_rows(v_tan, runs.prev_row),
                                                      np.where(span > 0, span, 1.0)), 0.0)
        w_half = sub_scaled(v_tan, 0.5 * self.dt / (1 - 0.5 * self.dt * law.ct / law.m_t), acc_tan)
        power = law.ct * dot3(w_half, v_tan)
        if np.ndim(has_kin):
            power = np.where(slip & has_kin, 0.0, power)
        elif has_kin:
            power = np.where(slip, 0.0, power)
        return acc_tan, power

    def _tangential_rows(self, merged: Merged, runs: Runs, normal: NormalRows, law: RowLaw, acc) -> TangentialRows:
        """Tangential state, speeds and powers per row. Rows with a known speed (stick branch in the
        dump, or a carried estimate) anchor the others (`fill_slip_speeds`); a new row whose speed
        the force hides takes the atoms dump's measured v_t."""
        rows, carried = merged.rows, merged.carried
        slip, known, pvisc, vt, ffric, impulse = self._slip_state(merged, runs, normal, law, acc)
        anchor = ~np.isnan(vt)
        speed, unanchored, anchor_row = fill_slip_speeds(runs.start, ~anchor, np.where(np.isnan(vt), 0.0, vt),
                                                         impulse, law.m_t)
        v_measured = sub_scaled(rows.vt_trans, normal.sign, rows.vt_rot)
        measured = ~carried & np.isfinite(v_measured[:, 0]) & ~known
        if measured.any():
            speed = np.where(measured, norm(v_measured), speed)
            unanchored = unanchored & ~measured
        p_tan = np.where(slip, ffric * speed, pvisc)
        v_stick, v_tan = self._tangential_velocity(merged, known, speed, anchor_row, measured, v_measured, law)
        finite = np.isfinite(v_measured[:, 0])
        if self.select != "both":
            has_kin = bool(finite.any())
        else:              # per row: as the rock and the ball tracker each decide it for their rows
            rock = self._rock(rows.ida, rows.idb)
            has_kin = np.where(rock, bool(finite[rock].any()), bool(finite[~rock].any()))
        acc_tan, p_discrete = self._discrete_viscous_power(rows, runs, normal, law, acc, v_tan, slip, has_kin)
        return TangentialRows(slip, known, pvisc, ffric, impulse, speed, unanchored, v_stick, v_tan, v_measured,
                              measured, p_tan, ~slip & known & ~carried, acc_tan, p_discrete, has_kin)

    def _tangential_interval_work(self, rows: ContactRows, runs: Runs, normal: NormalRows, tang: TangentialRows,
                                  law: RowLaw) -> np.ndarray:
        """Tangential work per row's preceding sample interval.

        Slip over each interval comes from the spring's own bookkeeping, not from the Coulomb test of
        its end samples (which the estimate of F_n,dyn can blur in a dense flow): in stick the spring
        takes up all relative motion, s_b = P_b(s_a + ∫v_t dt); what it did not take up is the slip,
        slipvec = P_b(s_a + ∫v_t dt) - s_b, P_b the projection on the tangent plane at b (LIGGGHTS
        projects the history every step); ∫v_t dt by the cubic Hermite rule with the contact point's
        relative acceleration (the trapezoid alone is off by ~20 % of the path over a strongly damped
        interval), minus dt²/6 (a_b - a_a): velocity Verlet moves by the half-step velocities, whose
        sum over the steps differs from the continuous ∫v dt by that telescoped term. Below the dead
        zone z the mismatch is the trapezoid's own error (a stick contact's v_t turns within an
        impact): stick. Above it the stuck fraction falls to 0 at frac = 1.
        """
        work = np.zeros(len(rows))
        fric = np.zeros(len(rows))
        i1 = runs.inner
        if not len(i1):
            return work, fric
        h, i0 = self.h, i1 - 1
        e_b = take_rows(normal.e_line, i1)
        vv, acc_tan, pvv = tang.v_tan, tang.acc_tan, tang.p_discrete
        shear0 = take_rows(rows.shear, i0)
        spring_path = (shear0 + 0.5 * h * (take_rows(vv, i0) + take_rows(vv, i1))
                       + (h * h / 12.0 - self.dt ** 2 / 6.0) * (take_rows(acc_tan, i0) - take_rows(acc_tan, i1)))
        spring_path = sub_scaled(spring_path, dot3(spring_path, e_b), e_b)
        slipvec = spring_path - take_rows(rows.shear, i1)
        v_mag = norm(vv)
        path = 0.5 * h * (v_mag[i0] + v_mag[i1])
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(path > 0, np.clip(norm(slipvec) / path, 0.0, 1.0), 0.0)
        z = np.clip((h * self.laws.w[rows.law[i1]]) ** 2 / 4, SLIP_DEAD_ZONE, 0.5)
        slid = (frac >= z) | tang.slip[i0] | tang.slip[i1]
        f_stick = np.where(frac >= z, (1.0 - frac) / (1.0 - z), 1.0)
        # the steps a+1 .. b of the interval: the trapezoid shifted by half a step
        work[i1] = f_stick * (0.5 * (pvv[i0] + pvv[i1]) * h + 0.5 * (pvv[i1] - pvv[i0]) * self.dt)
        self._stick_oscillator_work(work, rows, i1[tang.stick_ok[i0] & tang.stick_ok[i1] & ~slid], tang, law)
        self._friction_work(work, fric, rows, i1, slid, spring_path, slipvec, e_b, tang, law)
        return work, fric

    def _stick_oscillator_work(self, work, rows: ContactRows, sk, tang: TangentialRows, law: RowLaw) -> None:
        """Intervals with stick at both ends and no slip in between (the spring took up the motion):
        the tangential motion is the law's damped oscillator, like delta(t) (guard: the estimate no
        larger than twice the end powers' rectangle). In place."""
        if not len(sk):
            return
        vvec, pvv = tang.v_stick, tang.p_discrete
        law_sk, ct = rows.law[sk], law.ct[sk]
        s0, v0, s1, v1 = (take_rows(a, i) for i in (sk - 1, sk) for a in (rows.shear, vvec))
        eq = sum(interval_energy(self.laws.Qt, ct, s0[:, c], v0[:, c], s1[:, c], v1[:, c], law=law_sk)
                 for c in range(3))
        ok = (eq >= 0) & (eq <= 2 * np.maximum(pvv[sk], pvv[sk - 1]) * self.h)
        work[sk[ok]] = eq[ok]

    def _friction_work(self, work, fric, rows: ContactRows, i1, slid, spring_path, slipvec, e_b,
                       tang: TangentialRows, law: RowLaw) -> None:
        """Intervals that slid: the work of the spring force on the relative motion minus the change
        of its energy, -∫F_s.v_t dt - ΔU = k_t s̄ . slipvec, the friction force times the slip. It
        covers a steady slide (mu|F_n||v_t| h), a contact that only just reaches the limit (the
        overshoot, not |v_t| h) and the energy a clipped spring gives up as F_n falls. LIGGGHTS
        applies each step's clipped force -k_t s_{k+1} over that step's motion (a right-endpoint sum,
        not the trapezoid): + k_t (s_b - s_a) . ∫v_t dt (dt / h) / 2. (No clipping per interval: the
        slip term of a stick interval is zero-mean noise; the episode's sum is clipped.) In place; `fric`
        gets the same term alone (the energy books' friction part)."""
        i0 = i1 - 1
        sl = np.nonzero(slid)[0]
        s0, s1 = take_rows(rows.shear, i0[sl]), take_rows(rows.shear, i1[sl])
        s_mean = 0.5 * (s0 + s1)
        motion = take_rows(spring_path, sl) - s0
        e_sl = take_rows(e_b, sl)
        motion = sub_scaled(motion, dot3(motion, e_sl), e_sl)
        if np.ndim(tang.has_kin):
            right_end = np.where(tang.has_kin[i1[sl]], 0.5 * (self.dt / self.h), 0.0)
        else:
            right_end = 0.5 * (self.dt / self.h) if tang.has_kin else 0.0
        added = law.kt[i1[sl]] * (dot3(s_mean, take_rows(slipvec, sl)) + right_end * dot3(s1 - s0, motion))
        work[i1[sl]] += added
        fric[i1[sl]] = added

    # ---- episodes
    def _episode_sums(self, merged: Merged, runs: Runs, normal: NormalRows, tang: TangentialRows,
                      e_normal_rows, e_tangential_rows) -> EpisodeSums:
        """Sums per run, the peak overlap (between samples: the cubic Hermite of the sampled δ, dδ/dt)
        and, for runs continuing an open episode, that episode's sums so far."""
        seg, n_seg, i1 = runs.seg, runs.n_seg, runs.inner
        delta, u = merged.rows.delta, normal.u
        e_n = np.bincount(seg, e_normal_rows, n_seg)
        e_t = np.bincount(seg, e_tangential_rows, n_seg)
        if merged.secondary_energy is not None:
            e_n += np.bincount(seg, merged.secondary_energy, n_seg)
        dmax = np.full(n_seg, -np.inf)
        np.maximum.at(dmax, seg, delta)
        peak = i1[(u[i1 - 1] > 0) & (u[i1] <= 0)] if len(i1) else i1
        if len(peak):
            np.maximum.at(dmax, seg[peak], hermite_peak(delta[peak - 1], u[peak - 1], delta[peak], u[peak], self.h))
        unanchored = np.bincount(seg, tang.unanchored & ~merged.carried, n_seg) > 0
        sums = EpisodeSums(e_n, e_t, dmax, unanchored, np.empty(n_seg), np.empty(n_seg))
        cont = runs.continued
        if cont.any():
            held, held_row = self.open, merged.open_index[runs.starts[cont]]
            e_n[cont] += held.e_n[held_row]
            e_t[cont] += held.e_t[held_row]
            dmax[cont] = np.maximum(dmax[cont], held.dmax[held_row])
            sums.t_start[cont] = held.t_start[held_row]
            sums.v_imp[cont] = held.v_imp[held_row]
            unanchored[cont] |= held.unanch[held_row]
        return sums

    def _start_episodes(self, merged: Merged, runs: Runs, normal: NormalRows, tang: TangentialRows,
                        law: RowLaw, sums: EpisodeSums) -> None:
        """New episodes are extrapolated back to the touch with a discrete leapfrog (LIGGGHTS' own
        steps, see reconstruct.discrete_end) plus the first sample's own step; contacts present in
        the stream's first frame began before the recording: nothing to extrapolate (a resting
        contact would otherwise be run back as a free oscillator). The tangential work of the steps
        before the first sample and of its own step, in LIGGGHTS' steps like the normal part: in
        stick the free tangential oscillator back over those steps plus the own step at the discrete
        power C_t w.v; sliding, the friction power rising from 0 at the touch. In place."""
        fresh = ~runs.continued
        if not fresh.any():
            return
        rows, r0, dt = merged.rows, runs.starts[fresh], self.dt
        delta, u = rows.delta[r0], normal.u[r0]
        kn, cn, m_star = law.kn[r0], law.cn[r0], law.m_star[r0]
        n_before, e_before, w_touch, tau = discrete_end(delta, u, kn, cn, m_star, dt, self.every + 1, backward=True)
        pre = rows.frame[r0] * self.every <= self.first_step
        n_before = np.where(pre, 0, n_before)
        e_before = np.where(pre, 0.0, e_before)
        tau = np.where(pre, 0.0, tau)
        sums.t_start[fresh] = self._frame_time(rows.frame)[r0] - tau
        sums.v_imp[fresh] = np.maximum(w_touch, 0.0)
        sums.e_n[fresh] += e_before + np.where(pre, 0.0, step_dissipation(delta, u, kn, cn, m_star, dt))
        stick = tang.stick_ok[r0]
        p_tan = tang.p_tan[r0]
        own = np.where(pre, 0.0, np.where(stick, tang.p_discrete[r0], p_tan) * dt)
        before, _ = spring_steps(take_rows(rows.shear, r0), take_rows(tang.v_stick, r0), law.kt[r0], law.ct[r0],
                                 law.m_t[r0], dt, n_before,
                                 backward=True)
        sums.e_t[fresh] += own + np.where(stick, before, 0.5 * p_tan * n_before * dt)
        slid = tang.slip[r0] & ~stick
        sums.e_fric[fresh] += np.where(slid, np.where(pre, 0.0, p_tan * dt) + 0.5 * p_tan * n_before * dt, 0.0)

    def _end_episodes(self, rows: ContactRows, runs: Runs, normal: NormalRows, tang: TangentialRows,
                      law: RowLaw, sums: EpisodeSums, last_frame: int) -> None:
        """Episodes whose last row is before this batch's last frame ended in it: run forward to the
        separation; the spring energy left when the contact opens is lost with the history. Then
        the sums are clipped at 0. In place."""
        last = runs.ends
        ended = rows.frame[last] < last_frame
        sums.ended = ended
        sums.t_end = self._frame_time(rows.frame)[last].copy()
        if ended.any():
            re_, dt = last[ended], self.dt
            n_after, e_after, _, tau = discrete_end(rows.delta[re_], normal.u[re_], law.kn[re_], law.cn[re_],
                                                    law.m_star[re_], dt, self.every + 1, backward=False)
            sums.t_end[ended] += tau
            sums.e_n[ended] += e_after
            shear_last = take_rows(rows.shear, re_)
            after, s_end = spring_steps(shear_last, take_rows(tang.v_stick, re_), law.kt[re_], law.ct[re_],
                                        law.m_t[re_], dt, n_after, backward=False)
            spring_end = 0.5 * law.kt[re_] * norm2(s_end)
            spring_last = 0.5 * law.kt[re_] * norm2(shear_last)
            sums.e_t[ended] += np.where(tang.stick_ok[re_], after + spring_end,
                                        0.5 * tang.p_tan[re_] * n_after * dt + spring_last)
            sums.e_fric[ended] += np.where(tang.slip[re_] & ~tang.stick_ok[re_], 0.5 * tang.p_tan[re_] * n_after * dt,
                                           0.0)
        np.maximum(sums.e_n, 0.0, out=sums.e_n)
        np.maximum(sums.e_t, 0.0, out=sums.e_t)

    def _keep_open(self, rows: ContactRows, runs: Runs, normal: NormalRows, tang: TangentialRows,
                   sums: EpisodeSums) -> None:
        """The new open state: the last row of every episode that did not end."""
        still = ~sums.ended
        last = runs.ends[still]
        self.open = OpenContacts(rows.take(last), normal.u[last], normal.sign[last], tang.slip[last],
                                 np.where(tang.unanchored[last], np.nan, tang.speed[last]), take_rows(tang.v_tan, last),
                                 tang.pvisc[last], tang.ffric[last], tang.impulse[last], sums.t_start[still],
                                 sums.e_n[still], sums.e_t[still], sums.v_imp[still], sums.dmax[still],
                                 sums.unanchored[still])

    # ---- the energy books
    def _book(self, merged: Merged, runs: Runs, normal: NormalRows, law: RowLaw, sums: EpisodeSums, kin,
              frames) -> None:
        """Book this batch's growth of every contact's sums (before `_keep_open` replaces the open
        state), the rolling-friction work of its new rows and the stored spring energy at its last frame."""
        rows, cont = merged.rows, runs.continued
        base_n, base_t = np.zeros(runs.n_seg), np.zeros(runs.n_seg)
        if cont.any():
            held_row = merged.open_index[runs.starts[cont]]
            base_n[cont], base_t[cont] = self.open.e_n[held_row], self.open.e_t[held_row]
        last = runs.ends
        d_t = sums.e_t - base_t
        self.book.add_contacts(rows.ida[last], rows.idb[last], rows.frame[last], sums.e_n - base_n,
                               d_t - sums.e_fric, sums.e_fric)
        if kin is not None and len(kin.steps):
            new = np.nonzero(~merged.carried & (rows.frame * self.every > self.first_step))[0]
            ok, power = rolling_power(kin, rows.frame[new] * self.every, rows.ida[new], rows.idb[new],
                                      normal.e_line[new], self.laws.mu_r[rows.law[new]], law.kn[new], rows.delta[new],
                                      self.p.radius_by_id)
            new = new[ok]
            self.book.add_rolling(rows.ida[new], rows.idb[new], rows.frame[new], power * self.h)
            if self.wall:
                self._book_wall_work(rows, new, normal, law, kin)
        self._book_elastic(merged, frames, law)

    def _book_wall_work(self, rows: ContactRows, new: np.ndarray, normal: NormalRows, law: RowLaw, kin) -> None:
        """The walls' work on the particles F . v_wall over each new row's sample interval (a check of
        the torque file's drum work): F the applied force on the particle (dumped F_n, and F_t or, where
        the spring is at the Coulomb limit, the clipped spring -k_t s), v_wall at the contact point
        x + (R - δ) e (rigid rotation; the shell's facets move with their mid-line, the shell cylinder
        as LIGGGHTS moves it, see kinematics.tangential_velocity_parts); also Ω . (x_c x F), the same
        work as the walls' torque about the axis counts it."""
        if not len(new):
            return
        k = np.searchsorted(kin.steps, rows.frame[new] * self.every)
        e = take_rows(normal.e_line, new)
        ida = rows.ida[new]
        x_a = gather(kin.x, k, ida)
        x_c = x_a + scale(self.p.radius_by_id[ida] - rows.delta[new], e)
        fn, ft, shear = (take_rows(a, new) for a in (rows.fn, rows.ft, rows.shear))
        kt = law.kt[new]
        spring = kt * norm(shear)
        slid = spring >= (1 - APPLIED_SLIP_BAND) * law.mu[new] * norm(fn)
        force = fn + where_rows(slid, scale(-kt, shear), ft)
        omega = self.wall_omega_vec
        on_shell = np.zeros(len(new), bool)
        if self.shell is not None and np.any(omega != 0):
            axis = omega / np.linalg.norm(omega)
            on_shell = (rows.key[new] % 64 == self.shell["mesh"]) & (np.abs(e @ axis) < 0.5)
        point = x_c.copy()
        if on_shell.any():     # (drum axis y: polar angle atan2(z, x), as in engine.mesh)
            facet = 2 * np.pi / int(self.shell["n_facets"])
            xs = x_c[on_shell]
            theta_mid = (np.floor(np.mod(np.arctan2(xs[:, 2], xs[:, 0]), 2 * np.pi) / facet) + 0.5) * facet
            point[on_shell] = np.c_[self.shell["radius_m"] * np.cos(theta_mid), xs[:, 1],
                                    self.shell["radius_m"] * np.sin(theta_mid)]
        v_wall = cross3(omega, point)
        for c in range(3):
            v_wall[:, c] += self.wall_velocity[c]
        if self.cylinder is not None:
            on_cyl = np.flatnonzero(rows.key[new] % 64 == self.cylinder.mesh)
            v_wall[on_cyl] = self.cylinder.velocity(take_rows(x_a, on_cyl), self.p.type_by_id[ida[on_cyl]])
        # and what the mesh's torque (r x F about the axis, r the contact point) makes of it: Ω . (x_c x F)
        torque_power = (cross3(x_c, force) @ omega) + force @ self.wall_velocity
        work, torque_work, frame = dot3(force, v_wall) * self.h, torque_power * self.h, rows.frame[new]
        for _, part in self._labels(self._rock(ida, rows.idb[new])):
            self.book.add_wall_work(frame[part], work[part], torque_work[part])

    def _book_elastic(self, merged: Merged | None, frames, law: RowLaw | None = None) -> None:
        """The spring energy ½ k_n δ² + ½ k_t |s|² of the contacts at the batch's last frame (and at
        the stream's first frame)."""
        if self.book is None:
            return
        checks = [(frames[-1].step, False)]
        if not self._first_frame_booked:
            checks.insert(0, (frames[0].step, True))
            self._first_frame_booked = True
        rows = merged.rows if merged is not None else None
        rock = self._rock(rows.ida, rows.idb) if rows is not None else np.zeros(0, bool)
        for label, _ in self._labels(rock):
            for step, first in checks:
                energy = 0.0
                if rows is not None:
                    at = np.nonzero(rows.frame * self.every == step)[0]
                    if self.select == "both":      # this label's rows among them, in their order
                        at = at[rock[at] == (label == "rock")]
                    energy = 0.5 * float((law.kn[at] * rows.delta[at] ** 2).sum()
                                         + (law.kt[at] * norm2(take_rows(rows.shear, at))).sum())
                self.book.add_elastic(f"{self.role}:{label}", int(step), energy, first)

    def min_open_start(self) -> float:
        """The earliest start of an open (rock) contact, the events' horizon (np.inf if none)."""
        t = self.open.t_start[self._rock(self.open.rows.ida, self.open.rows.idb)]
        return float(t.min()) if len(t) else np.inf

    def close(self) -> Episodes | None:
        """End of stream: contacts still open end at their last sample, flagged open_at_end."""
        held = self.open
        if not held.n:
            return None
        t_end = self._frame_time(held.rows.frame)
        self.open = OpenContacts.empty()
        rock = np.flatnonzero(self._rock(held.rows.ida, held.rows.idb))
        if not len(rock):
            return None
        unanch = held.unanch[rock]
        self.n_unanchored += int(unanch.sum())
        return Episodes(held.rows.ida[rock], held.rows.idb[rock], held.t_start[rock], t_end[rock], held.e_n[rock],
                        held.e_t[rock], held.v_imp[rock], held.dmax[rock], np.ones(len(rock), bool), unanch)
