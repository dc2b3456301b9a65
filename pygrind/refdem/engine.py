"""Reference DEM integrator: spheres, the deck's contact law, an analytic rotating drum, exact dissipation.

Time stepping is velocity-Verlet exactly as LIGGGHTS' ``fix nve/sphere`` orders it (§2.2, Eqs. 2.36-2.48):

    v += dt/2 F/m ;  w += dt/2 T/I ;  x += dt v          (initial_integrate)
    F, T <- contact law at x(n+1) with the half-step velocities v(n+1/2), w(n+1/2)
    v += dt/2 F/m ;  w += dt/2 T/I                       (final_integrate)

with I = 2/5 m R^2 and the time step of Eq. (3.3) (``derive(cfg).dt``).

Exact dissipation (Eq. 3.4, "damping force times displacement").  In this scheme the kinetic energy
measured at half steps changes by exactly sum_n F(n) . (x(n+1) - x(n-1))/2, i.e. the force of step n
works on the *central* velocity v_c(n) = (v(n-1/2) + v(n+1/2))/2.  Each contact therefore accumulates,
every step it is in contact,

    e_normal     += cn vn v_c,n dt          (work of the normal dashpot, Eq. 3.4; = cn vn^2 dt + O(dt^2))
    e_tangential += -F_t . v_c,t dt         (all work of the tangential force: viscous while sticking,
                                             Coulomb friction while sliding; the spring's stored energy
                                             telescopes to what is left when the contact ends, and that
                                             is lost with the history, as in LIGGGHTS)

where v_c is the contact-point relative velocity at the central time (v(n+1/2) = v(n-1/2) + dt F/m is
known once all forces of the step are summed).  The only other sinks or sources of mechanical energy
are the rolling-friction torque (Eq. 2.49; tracked as a total, not allocated, as in the thesis), the
work of the turning drum, and the O(kn v^2 dt^2) elastic residue of a contact's first and last step
(the discrete spring's onset; LIGGGHTS has the same).  ``totals`` holds every term, so the energy balance
closes.

Neighbours: a Verlet list from scipy.spatial.cKDTree with a skin, rebuilt when a particle has moved more
than skin/2.  Wall contacts are found every step against the analytic drum (:mod:`.walls`), among the
particles within a skin of a drum surface at the last rebuild.  Contact state (shear history and episode
accumulators) lives in one table with a row for every pair of the Verlet list (carried across rebuilds
by the pair's key) and one for every (particle, drum surface) key; each step gathers the rows of the
contacts that touch, updates them and writes them back.  Pair and wall contacts go through the contact
law in one vectorised pass, pairs first, then wall contacts in key order.

Layout: with a few hundred contacts per step the cost is numpy's per-call overhead, so the step is
written for few calls on contiguous data: vectors are component-major (3, m) arrays (the particles'
x, v, w are stored so that ``p.x.T`` is contiguous), and the law is :mod:`pygrind.contact_law`'s in that
layout (:mod:`.contact`), rounding as the row-per-contact form does.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from ..derived import ContactTable
from ..geometry import GRAVITY_M_S2
from .contact import (cross_rows, dot_rows, normal_force, relative_velocity_rows, rolling_torque_rows,
                      tangential_force_rows)
from .walls import AnalyticDrum, WallRows

G_VEC = np.array(GRAVITY_M_S2)

EPISODE_FIELDS = ("i", "j", "elem", "t_start", "t_end", "e_n", "e_t", "v_impact", "delta_max", "open_at_end")


@dataclass
class Particles:
    """Particle state (SI). ptype is the 1-based atom type (1 ball, 2.. rock sizes)."""
    x: np.ndarray
    v: np.ndarray
    w: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    ptype: np.ndarray

    @property
    def n(self) -> int:
        return len(self.radius)

    @property
    def inertia(self) -> np.ndarray:
        return 0.4 * self.mass * self.radius ** 2

    @classmethod
    def make(cls, x, radius, mass, ptype, v=None, w=None) -> "Particles":
        x = np.array(x, float).reshape(-1, 3)
        n = len(x)
        v = np.zeros((n, 3)) if v is None else np.array(v, float).reshape(n, 3)
        w = np.zeros((n, 3)) if w is None else np.array(w, float).reshape(n, 3)
        return cls(x, v, w, np.broadcast_to(np.asarray(radius, float), (n,)).copy(),
                   np.broadcast_to(np.asarray(mass, float), (n,)).copy(),
                   np.broadcast_to(np.asarray(ptype, int), (n,)).copy())


#: fields of the contact-state table (_StateTable.vals): shear history (3), then the episode's accumulators
SHEAR, T0, E_N, E_T, VIMP, DMAX = slice(0, 3), 3, 4, 5, 6, 7
N_STATE = 8
#: rows of the per-contact constants (RefDEM.pair_coef per pair, RefDEM.wall_coef per particle)
KN, CN, KT, CT, MU, MU_R, R_STAR, RAD_I, RAD_J, KIND = range(10)
#: bincount offsets of the four BALANCE_TERMS columns of Totals.by_kind_J (5 kinds each)
_KIND_OFFSETS = 5 * np.arange(4)[:, None]


@dataclass
class _ContactState:
    """Per-contact state aligned with a sorted key array (views into the engine's state table)."""
    keys: np.ndarray
    shear: np.ndarray
    active: np.ndarray
    t0: np.ndarray
    e_n: np.ndarray
    e_t: np.ndarray
    vimp: np.ndarray
    dmax: np.ndarray


class _StateTable:
    """State of every possible contact, one entry each: the pairs of the Verlet list (sorted by key
    i * n + j), then every (particle, drum surface) key p * n_elem + elem.

    vals (entries, N_STATE): shear history and episode accumulators (SHEAR .. DMAX); active: the
    contact is on; who (3, entries): i, j (-1 for the drum) and elem (-1 for a pair) of its
    episodes.  A contact's shear is zero while it is off; its accumulators are reset when it starts.
    """

    def __init__(self, pair_keys: np.ndarray, pi: np.ndarray, pj: np.ndarray, n: int, n_elem: int):
        self.pair_keys, self.n_pair = pair_keys, len(pair_keys)
        size = self.n_pair + n * n_elem
        self.vals = np.zeros((size, N_STATE))
        self.active = np.zeros(size, bool)
        wk = np.arange(n * n_elem)
        self.who = np.vstack([np.concatenate([pi, wk // n_elem]), np.concatenate([pj, np.full(n * n_elem, -1)]),
                              np.concatenate([np.full(self.n_pair, -1), wk % n_elem])]).astype(np.int64)

    def carry_from(self, old: "_StateTable") -> np.ndarray:
        """Take over old's state (pairs by key, drum contacts as they are); returns the entries of old's
        pairs not carried over."""
        n_new, n_old = self.n_pair, old.n_pair
        self.vals[n_new:] = old.vals[n_old:]
        self.active[n_new:] = old.active[n_old:]
        if n_old and n_new:
            pos = np.minimum(np.searchsorted(old.pair_keys, self.pair_keys), n_old - 1)
            found = np.nonzero(old.pair_keys[pos] == self.pair_keys)[0]
            src = pos[found]
            self.vals[found] = old.vals[src]
            self.active[found] = old.active[src]
            kept = np.zeros(n_old, bool)
            kept[src] = True
            return np.nonzero(~kept)[0]
        return np.arange(n_old)

    def view(self, part: str) -> _ContactState:
        """The pair ("pair") or drum ("wall") contacts as a _ContactState of views ((m, 3) shear)."""
        sl = slice(0, self.n_pair) if part == "pair" else slice(self.n_pair, len(self.active))
        v = self.vals[sl]
        keys = self.pair_keys if part == "pair" else np.arange(len(self.active) - self.n_pair)
        return _ContactState(keys, v[:, SHEAR], self.active[sl], v[:, T0], v[:, E_N], v[:, E_T], v[:, VIMP],
                             v[:, DMAX])


@dataclass
class Totals:
    """Cumulative energy terms (J) since the engine was built, all contacts (ball-ball included)."""
    e_normal: float = 0.0        # normal dashpot work, Eq. (3.4)
    e_tangential: float = 0.0    # tangential work (viscous + friction + history lost at contact end)
    e_rolling: float = 0.0       # work of the rolling-friction torques (Eq. 2.49), positive = dissipated
    drum_work: float = 0.0       # work done by the drum on the particles
    sliding_contact_steps: int = 0   # contact-steps in the Coulomb-sliding regime (diagnostic)
    by_kind: dict = field(default_factory=dict)
    #: the same terms per contact kind (rows: pygrind.energy.store.BALANCE_KINDS; columns BALANCE_TERMS:
    #: normal, tangential viscous (the dashpot -C_t v_t of sticking rows), tangential friction (the rest
    #: of the tangential work: sliding rows and the spring energy lost with the history), rolling)
    by_kind_J: np.ndarray = field(default_factory=lambda: np.zeros((5, 4)))


class RefDEM:
    """Velocity-Verlet DEM of spheres in an (optional) rotating analytic drum.

    drum_motion(t) -> (rotation angle (rad), angular speed omega (rad/s)) of the drum at time t;
    the angular velocity vector is -omega y_hat.  gravity: (3,) m/s^2.

    The engine works on p in place; p.x, p.v and p.w are replaced by copies stored component-major
    (``np.asfortranarray``: same (n, 3) values, ``p.x.T`` is contiguous), as f and tq are.
    """

    def __init__(self, p: Particles, table: ContactTable, dt_s: float, drum: AnalyticDrum | None = None,
                 drum_motion: Callable[[float], tuple[float, float]] | None = None,
                 gravity=G_VEC, skin_m: float | None = None, t0_s: float = 0.0):
        if dt_s <= 0:
            raise ValueError(f"dt_s = {dt_s!r}; allowed (0, inf)")
        p.x, p.v, p.w = (np.asfortranarray(a, dtype=float) for a in (p.x, p.v, p.w))
        self.p, self.table, self.dt, self.drum = p, table, float(dt_s), drum
        self.drum_motion = drum_motion or (lambda t: (0.0, 0.0))
        self.g = np.asarray(gravity, float)
        self.t = float(t0_s)
        self.nstep = 0
        self.inv_m = 1.0 / p.mass
        self.inv_I = 1.0 / p.inertia
        self._weight = np.ascontiguousarray((p.mass[:, None] * self.g).T)      # (3, n) N
        self._off6 = p.n * np.arange(6)[:, None]      # bincount offsets of the 6 force/torque components
        self.skin = float(skin_m if skin_m is not None else 0.5 * p.radius.min())
        self.ti = p.ptype - 1                         # 0-based type index into the table
        self.wall_t = table.n_types - 1
        tw, r, ti = self.wall_t, p.radius, self.ti
        self._ball = p.ptype == 1
        # per particle, the constants of its drum contacts (rows KN .. KIND; R* = R_i, RAD_J unused)
        self.wall_coef = np.vstack([table.kn[ti, tw], table.cn[ti, tw], table.kt[ti, tw], table.ct[ti, tw],
                                    table.friction[ti, tw], table.rolling_friction[ti, tw], r, r,
                                    np.zeros(p.n), np.where(self._ball, 4, 2)])
        self.totals = Totals()
        self.ended: list[tuple] = []                  # finished contact episodes, raw (see _emit)
        self.torque_drum = 0.0                        # N m, positive opposes rotation
        self.n_builds = 0
        self.rot, self.omega = self.drum_motion(self.t)
        if drum is not None:
            drum.set_max_radius(float(p.radius.max()))
        n_elem = drum.n_elem if drum else 1
        self.n_elem = n_elem
        self.state: _StateTable | None = None
        self._build_neighbours()
        self.f = np.zeros((3, p.n)).T
        self.tq = np.zeros((3, p.n)).T
        self._forces()

    @property
    def pstate(self) -> _ContactState:
        """State of the Verlet-list pairs (views), aligned with pi, pj."""
        return self.state.view("pair")

    @property
    def wstate(self) -> _ContactState:
        """State of the particle-drum contacts (views), one row per key particle * n_elem + surface."""
        return self.state.view("wall")

    # ------------------------------------------------------------------ neighbours
    def _build_neighbours(self) -> None:
        x, r, s = self.p.x, self.p.radius, self.skin
        n = len(r)
        big = r > 2.0 * r.min()
        groups = [np.nonzero(big)[0], np.nonzero(~big)[0]]
        groups = [g for g in groups if len(g)]
        trees = [cKDTree(x[g]) for g in groups]
        rmax = [r[g].max() for g in groups]
        ii, jj = [], []
        for a in range(len(groups)):
            for b in range(a, len(groups)):
                cut = rmax[a] + rmax[b] + s
                if a == b:
                    pr = trees[a].query_pairs(cut, output_type="ndarray")
                    if len(pr):
                        ii.append(groups[a][pr[:, 0]]); jj.append(groups[a][pr[:, 1]])
                else:
                    lists = trees[a].query_ball_tree(trees[b], cut)
                    cnt = np.fromiter((len(l) for l in lists), int, len(lists))
                    if cnt.sum():
                        ii.append(np.repeat(groups[a], cnt))
                        jj.append(groups[b][np.concatenate([np.asarray(l, int) for l in lists])])
        if ii:
            i, j = np.concatenate(ii), np.concatenate(jj)
            lo, hi = np.minimum(i, j), np.maximum(i, j)
            d = np.linalg.norm(x[lo] - x[hi], axis=1)
            keep = d < r[lo] + r[hi] + s
            lo, hi = lo[keep], hi[keep]
            keys = lo.astype(np.int64) * n + hi
            order = np.argsort(keys)
            keys, lo, hi = keys[order], lo[order], hi[order]
        else:
            keys = np.zeros(0, np.int64)
            lo = hi = np.zeros(0, int)
        old = self.state
        self.state = _StateTable(keys, lo, hi, n, self.n_elem)
        if old is not None:
            lost = self.state.carry_from(old)
            lost = lost[old.active[lost]]
            if len(lost):   # cannot happen with skin/2 rebuilds, kept for safety
                self._emit(old, lost, self.t)
        self.pi, self.pj = lo, hi
        self.pair_ti, self.pair_tj = self.ti[lo], self.ti[hi]
        tb, ti, tj = self.table, self.pair_ti, self.pair_tj
        bl = self._ball
        # per pair (rows KN .. KIND): kn, cn, kt, ct, mu, mu_r, R*, R_i, R_j and the contact kind
        # (BALANCE_KINDS row: 0 rock-rock, 1 ball-rock, 3 ball-ball)
        n_ball = bl[lo].astype(int) + bl[hi]
        self.pair_coef = np.vstack([tb.kn[ti, tj], tb.cn[ti, tj], tb.kt[ti, tj], tb.ct[ti, tj],
                                    tb.friction[ti, tj], tb.rolling_friction[ti, tj],
                                    r[lo] * r[hi] / (r[lo] + r[hi]), r[lo], r[hi],
                                    np.where(n_ball == 2, 3, n_ball)]).reshape(10, -1)
        self._pair_rsum = r[lo] + r[hi]
        self.x_built = np.array(x.T)
        # particles that can touch the drum before the next rebuild (they move < skin/2 until then)
        self.wall_cand = self.drum.candidates(x, r, s) if self.drum is not None else None
        self._wall_set = self.drum.candidate_set(self.wall_cand, r) if self.drum is not None else None
        self.n_builds += 1

    # ------------------------------------------------------------------ episodes
    def _emit(self, st: _StateTable, entries: np.ndarray, t_end: float, open_at_end: bool = False) -> None:
        """Record the episodes of the contacts `entries` of st as finished at t_end."""
        self.ended.append((st.who.take(entries, axis=1), st.vals.take(entries, axis=0).T, float(t_end),
                           bool(open_at_end)))

    def pop_episodes(self) -> dict[str, np.ndarray]:
        """Finished contact episodes since the last call (raw: i, j (-1 wall), elem (-1 pair), ...)."""
        if not self.ended:
            return {k: np.zeros(0, np.int64 if k in ("i", "j", "elem") else bool if k == "open_at_end" else float)
                    for k in EPISODE_FIELDS}
        who = np.concatenate([e[0] for e in self.ended], axis=1)
        vals = np.concatenate([e[1] for e in self.ended], axis=1)
        cnt = [e[0].shape[1] for e in self.ended]
        out = {"i": who[0], "j": who[1], "elem": who[2], "t_start": vals[T0],
               "t_end": np.repeat([e[2] for e in self.ended], cnt), "e_n": vals[E_N], "e_t": vals[E_T],
               "v_impact": vals[VIMP], "delta_max": vals[DMAX],
               "open_at_end": np.repeat(np.array([e[3] for e in self.ended], bool), cnt)}
        self.ended = []
        return {k: out[k] for k in EPISODE_FIELDS}

    def active_t_start_min(self) -> float:
        """Earliest start time of a contact still going on (inf if none)."""
        st = self.state
        return float(st.vals[st.active, T0].min()) if st.active.any() else np.inf

    def flush_active(self) -> None:
        """End every ongoing contact now (end of the run), so its episode is reported."""
        st = self.state
        a = np.nonzero(st.active)[0]
        if len(a):
            self._emit(st, a, self.t, open_at_end=True)
            st.active[a] = False

    # ------------------------------------------------------------------ forces
    def _forces(self) -> None:
        """Forces and torques at the current positions and half-step velocities (self.f, self.tq),
        with the contacts' episode bookkeeping and exact work.

        One pass over all contacts of the step: pair contacts (in Verlet-list order) then drum
        contacts (in key order), their state gathered from the state table and written back."""
        st, t_prev = self.state, self.t - self.dt
        c, pdelta, pen = self._touching_pairs()
        wr = self._touching_walls()
        srow = c if wr is None else np.concatenate([c, st.n_pair + wr.key])
        # contacts that were on and are not any more end at t_prev; their shear is dropped
        now = np.zeros(len(st.active), bool)
        now[srow] = True
        ended = (st.active > now).nonzero()[0]
        if len(ended):
            self._emit(st, ended, t_prev)
            st.vals[ended, SHEAR] = 0.0
        self.torque_drum = 0.0
        if len(srow):
            self._contacts_step(srow, c, pdelta, pen, wr)
        else:
            self.f, self.tq = self._weight.copy().T, np.zeros((3, self.p.n)).T
        st.active = now

    def _touching_pairs(self):
        """Pairs of the Verlet list in contact now: their list indices, overlaps (m) and unit normals
        from j to i (3, m)."""
        xt = self.p.x.T
        dvec = xt.take(self.pi, axis=1)
        dvec -= xt.take(self.pj, axis=1)
        dist = np.sqrt(dot_rows(dvec, dvec))
        delta = self._pair_rsum - dist
        c = (delta > 0).nonzero()[0]
        return c, delta.take(c), dvec.take(c, axis=1) / dist.take(c)

    def _touching_walls(self) -> WallRows | None:
        """Particle-drum contacts now (None without a drum), sorted by key (particle, surface)."""
        if self.drum is None:
            return None
        return self.drum.contact_rows(self._wall_set, self.p.x.T, self.rot, self.omega)

    def _contacts_step(self, srow: np.ndarray, c: np.ndarray, pdelta: np.ndarray, pen: np.ndarray,
                       wr: WallRows | None) -> None:
        """The contact law over all contacts (pairs c, then the drum's wr; state entries srow), the
        resulting forces and torques (self.f, self.tq), the drum torque, and each contact's episode
        state and exact work (module docstring).  Vectors are (3, m), one column per contact."""
        p, st, dt, tot = self.p, self.state, self.dt, self.totals
        vt_, wt_ = p.v.T, p.w.T
        n_pair = len(c)
        i_p, j = self.pi.take(c), self.pj.take(c)
        pc = self.pair_coef.take(c, axis=1)
        if wr is None or not len(wr.pid):
            idx, delta, en, coef, v_wall = i_p, pdelta, pen, pc, None
            v_j, w_j = vt_.take(j, axis=1), wt_.take(j, axis=1)
        else:
            pid, v_wall = wr.pid, wr.v_wall
            z = np.zeros((3, len(pid)))
            idx = np.concatenate([i_p, pid])
            delta = np.concatenate([pdelta, wr.delta])
            en = np.concatenate([pen, wr.en], axis=1)
            coef = np.concatenate([pc, self.wall_coef.take(pid, axis=1)], axis=1)
            v_j = np.concatenate([vt_.take(j, axis=1), v_wall], axis=1)
            w_j = np.concatenate([wt_.take(j, axis=1), z], axis=1)
        m = len(idx)
        kn, cn = coef[KN], coef[CN]
        cr_i = coef[RAD_I] - 0.5 * delta               # contact radii R - delta/2 (0 on the drum's side)
        cr_j = coef[RAD_J] - 0.5 * delta
        cr_j[n_pair:] = 0.0
        vi, wi = vt_.take(idx, axis=1), wt_.take(idx, axis=1)
        rows = st.vals.take(srow, axis=0)               # this step's contact state, written back at the end
        srows = rows.T
        # the law (pygrind.contact_law); contacts new this step start an episode (start, impact speed)
        vn, vt = relative_velocity_rows(vi, v_j, wi, w_j, cr_i, cr_j, en)
        new = (~st.active.take(srow)).nonzero()[0]
        if len(new):
            srows[:, new] = 0.0
            srows[T0, new] = self.t
            srows[VIMP, new] = -vn.take(new)
        np.maximum(srows[DMAX], delta, out=srows[DMAX])
        fn = normal_force(kn, cn, delta, vn)
        ft, shear, slide = tangential_force_rows(srows[SHEAR], vt, en, dt, coef[KT], coef[CT], coef[MU], fn)
        srows[SHEAR] = shear
        tot.sliding_contact_steps += int(np.count_nonzero(slide))
        wrel = wi - w_j
        mr = rolling_torque_rows(wrel, en, coef[MU_R], kn, delta, coef[R_STAR])
        f_on_i = fn * en + ft
        # forces and torques on i (all contacts) and on j (pairs), summed per particle
        enxft = cross_rows(en, ft)
        vals = np.empty((6, m + n_pair))
        vals[:3, :m] = f_on_i
        vals[3:, :m] = -cr_i * enxft + mr
        vals[:3, m:] = -f_on_i[:, :n_pair]
        vals[3:, m:] = -cr_j[:n_pair] * enxft[:, :n_pair] - mr[:, :n_pair]
        if v_wall is not None:
            pt, fw = wr.point, f_on_i[:, n_pair:]
            self.torque_drum = float(-(pt[2] * fw[0] - pt[0] * fw[2]).sum())
        flat = (np.concatenate([idx, j]) + self._off6).ravel()
        ft6 = np.bincount(flat, vals.ravel(), 6 * p.n).reshape(6, p.n)
        f, tq = self._weight + ft6[:3], ft6[3:]
        self.f, self.tq = f.T, tq.T
        # exact work with the central velocities: v(n+1/2) = v(n-1/2) + dt F/m
        vh = vt_ + dt * f * self.inv_m
        wh = wt_ + dt * tq * self.inv_I
        whi = wh.take(idx, axis=1)
        vh_j, wh_j = vh.take(j, axis=1), wh.take(j, axis=1)
        if v_wall is not None:
            vh_j, wh_j = np.concatenate([vh_j, v_wall], axis=1), np.concatenate([wh_j, z], axis=1)
        vn2, vt2 = relative_velocity_rows(vh.take(idx, axis=1), vh_j, whi, wh_j, cr_i, cr_j, en)
        vts = vt + vt2
        # rows: normal, tangential viscous, tangential friction, rolling (BALANCE_TERMS), all tangential
        work = np.empty((5, m))
        work[0] = cn * vn * 0.5 * (vn + vn2) * dt
        work[4] = -dot_rows(ft, vts) * (0.5 * dt)
        work[3] = -dot_rows(mr, wrel + whi - wh_j) * (0.5 * dt)
        work[1] = np.where(slide, 0.0, coef[CT] * dot_rows(vt, vts) * (0.5 * dt))
        np.subtract(work[4], work[1], out=work[2])
        srows[E_N] += work[0]
        srows[E_T] += work[4]
        st.vals[srow] = rows
        sums = work.sum(axis=1)
        tot.e_normal += float(sums[0])
        tot.e_tangential += float(sums[4])
        tot.e_rolling += float(sums[3])
        kind = coef[KIND].astype(np.intp)
        tot.by_kind_J += np.bincount((kind + _KIND_OFFSETS).ravel(), work[:4].ravel(), 20).reshape(4, 5).T
        if v_wall is not None:
            tot.drum_work += float(dot_rows(f_on_i[:, n_pair:], v_wall).sum() * dt)

    def elastic_energy(self) -> float:
        """Energy stored in the contact springs now (J): k_n δ²/2 + k_t |s|²/2 of every pair and wall contact."""
        tb, p = self.table, self.p
        pst = self.pstate
        c = np.nonzero(pst.active)[0]
        i, j = self.pi[c], self.pj[c]
        dl = p.radius[i] + p.radius[j] - np.linalg.norm(p.x[i] - p.x[j], axis=1)
        ti, tj = self.ti[i], self.ti[j]
        e = 0.5 * (tb.kn[ti, tj] * dl ** 2).sum() + 0.5 * (tb.kt[ti, tj] * (pst.shear[c] ** 2).sum(1)).sum()
        if self.drum is not None:
            wc = self.drum.contacts(p.x, p.radius, self.rot, self.omega)
            e += 0.5 * (tb.kn[self.ti[wc.pid], -1] * wc.delta ** 2).sum()
            wst = self.wstate          # (the shear of a drum contact is zero while it is off)
            e += 0.5 * (tb.kt[self.ti[wst.keys // self.n_elem], -1] * (wst.shear ** 2).sum(1)).sum()
        return float(e)

    def energy_books(self) -> dict:
        """A snapshot of the cumulative terms and the charge's energy now, for a window's balance
        (`pygrind.refdem.run.refdem_balance`): by_kind_J, drum_work, kinetic (half-step velocities,
        the exact-balance measure), potential and elastic energy (J)."""
        return {"by_kind_J": self.totals.by_kind_J.copy(), "drum_work": self.totals.drum_work,
                "kinetic": self.half_step_kinetic_energy(), "potential": self.potential_energy(),
                "elastic": self.elastic_energy(), "t_s": self.t}

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        p, dt = self.p, self.dt
        half = 0.5 * dt
        lim = (0.5 * self.skin) ** 2
        inv_m, inv_I = self.inv_m, self.inv_I
        for _ in range(n):
            x, v, w = p.x.T, p.v.T, p.w.T
            v += half * self.f.T * inv_m
            w += half * self.tq.T * inv_I
            x += dt * v
            self.nstep += 1
            self.t += dt
            self.rot, self.omega = self.drum_motion(self.t)
            disp = x - self.x_built
            if dot_rows(disp, disp).max() > lim:
                self._build_neighbours()
            self._forces()
            v += half * self.f.T * inv_m
            w += half * self.tq.T * inv_I

    # ------------------------------------------------------------------ diagnostics
    def kinetic_energy(self) -> float:
        p = self.p
        v, w = p.v.T, p.w.T
        return float(0.5 * (p.mass * dot_rows(v, v)).sum() + 0.5 * (p.inertia * dot_rows(w, w)).sum())

    def half_step_kinetic_energy(self) -> float:
        """Kinetic energy with the velocities v(n+1/2) = v(n) + dt/2 F/m (the exact-balance measure)."""
        p = self.p
        vh = p.v.T + 0.5 * self.dt * self.f.T * self.inv_m
        wh = p.w.T + 0.5 * self.dt * self.tq.T * self.inv_I
        return float(0.5 * (p.mass * dot_rows(vh, vh)).sum() + 0.5 * (p.inertia * dot_rows(wh, wh)).sum())

    def potential_energy(self) -> float:
        return float(-(self.p.mass[:, None] * self.g * np.ascontiguousarray(self.p.x)).sum())

    def n_contacts(self) -> tuple[int, int]:
        st = self.state
        return int(st.active[:st.n_pair].sum()), int(st.active[st.n_pair:].sum())
