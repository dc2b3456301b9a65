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
than skin/2; contact state (shear history and episode accumulators) is keyed by the pair and carried
across rebuilds.  Wall contacts are found every step against the analytic drum (:mod:`.walls`), among the
particles within a skin of a drum surface at the last rebuild, and keyed by (particle, surface).  Pair and
wall contacts go through the contact law in one vectorised pass.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from ..derived import ContactTable
from ..geometry import GRAVITY_M_S2
from .contact import cross3, normal_force, relative_velocity, rolling_torque_cdt, tangential_force
from .walls import AnalyticDrum

G_VEC = np.array(GRAVITY_M_S2)

EPISODE_FIELDS = ("i", "j", "elem", "t_start", "t_end", "e_n", "e_t", "v_impact", "delta_max", "open_at_end")


_AR6 = np.arange(6)


def _scatter6(idx: np.ndarray, vals: np.ndarray, n: int) -> np.ndarray:
    """Sum rows of vals (m, 6) into an (n, 6) array at rows idx (one bincount)."""
    flat = (idx[:, None] * 6 + _AR6).ravel()
    return np.bincount(flat, vals.ravel(), 6 * n).reshape(n, 6)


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


@dataclass
class _ContactState:
    """Per-contact state aligned with a sorted key array."""
    keys: np.ndarray
    shear: np.ndarray
    active: np.ndarray
    t0: np.ndarray
    e_n: np.ndarray
    e_t: np.ndarray
    vimp: np.ndarray
    dmax: np.ndarray

    @classmethod
    def empty(cls, keys: np.ndarray) -> "_ContactState":
        n = len(keys)
        return cls(keys, np.zeros((n, 3)), np.zeros(n, bool), np.zeros(n), np.zeros(n), np.zeros(n),
                   np.zeros(n), np.zeros(n))

    def remap(self, new_keys: np.ndarray) -> tuple["_ContactState", np.ndarray]:
        """State for new_keys (sorted); returns it and the indices of old entries not carried over."""
        new = _ContactState.empty(new_keys)
        if len(self.keys) and len(new_keys):
            pos = np.minimum(np.searchsorted(self.keys, new_keys), len(self.keys) - 1)
            found = self.keys[pos] == new_keys
            src = pos[found]
            for name in ("shear", "active", "t0", "e_n", "e_t", "vimp", "dmax"):
                getattr(new, name)[found] = getattr(self, name)[src]
            kept = np.zeros(len(self.keys), bool)
            kept[src] = True
            lost = np.nonzero(~kept)[0]
        else:
            lost = np.arange(len(self.keys))
        return new, lost


@dataclass
class _PairHits:
    """Pairs of the Verlet list in contact this step."""
    c: np.ndarray            # index into the pair list
    i: np.ndarray
    j: np.ndarray
    delta: np.ndarray        # overlap (m)
    en: np.ndarray           # (m, 3) unit normal from j to i


@dataclass
class _WallHits:
    """Particle-drum contacts this step, sorted by (particle, surface) key."""
    pid: np.ndarray
    delta: np.ndarray
    en: np.ndarray           # (m, 3) unit normal from the wall into the particle
    point: np.ndarray        # (m, 3) contact point on the wall
    v_wall: np.ndarray       # (m, 3) wall velocity there


@dataclass
class _ContactRows:
    """Pair rows then wall rows, as the contact law takes them."""
    n_pair: int
    idx: np.ndarray          # particle i of each row
    delta: np.ndarray
    en: np.ndarray
    cr_i: np.ndarray         # contact radii R - delta/2 (0 for the wall)
    cr_j: np.ndarray
    v_j: np.ndarray          # partner (or wall point) velocity
    w_j: np.ndarray          # partner angular velocity (0 for the wall)
    coef: np.ndarray         # (7, rows): kn, cn, kt, ct, mu, mu_r, R*
    pairs: _PairHits
    walls: _WallHits


@dataclass
class _LawResult:
    """The contact law's output per row."""
    vn: np.ndarray           # normal relative velocity (m/s)
    vt: np.ndarray           # (m, 3) tangential relative velocity (m/s)
    f_on_i: np.ndarray       # (m, 3) contact force on i (N)
    ft: np.ndarray           # (m, 3) its tangential part (N)
    mr: np.ndarray           # (m, 3) rolling-friction torque on i (N m)
    wrel: np.ndarray         # (m, 3) w_i - w_j (rad/s)
    slide: np.ndarray | None = None   # (m,) the row is in the Coulomb-sliding branch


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
    """

    def __init__(self, p: Particles, table: ContactTable, dt_s: float, drum: AnalyticDrum | None = None,
                 drum_motion: Callable[[float], tuple[float, float]] | None = None,
                 gravity=G_VEC, skin_m: float | None = None, t0_s: float = 0.0):
        if dt_s <= 0:
            raise ValueError(f"dt_s = {dt_s!r}; allowed (0, inf)")
        self.p, self.table, self.dt, self.drum = p, table, float(dt_s), drum
        self.drum_motion = drum_motion or (lambda t: (0.0, 0.0))
        self.g = np.asarray(gravity, float)
        self.t = float(t0_s)
        self.nstep = 0
        self.inv_m = 1.0 / p.mass
        self.inv_I = 1.0 / p.inertia
        self.skin = float(skin_m if skin_m is not None else 0.5 * p.radius.min())
        self.ti = p.ptype - 1                         # 0-based type index into the table
        self.wall_t = table.n_types - 1
        tw = self.wall_t
        self.wall_coef = np.array([table.kn[:, tw], table.cn[:, tw], table.kt[:, tw], table.ct[:, tw],
                                   table.friction[:, tw], table.rolling_friction[:, tw]])
        self.totals = Totals()
        self.ended: list[dict[str, np.ndarray]] = []  # finished contact episodes, raw
        self.torque_drum = 0.0                        # N m, positive opposes rotation
        self.n_builds = 0
        self.rot, self.omega = self.drum_motion(self.t)
        if drum is not None:
            drum.set_max_radius(float(p.radius.max()))
        n_elem = drum.n_elem if drum else 1
        self.n_elem = n_elem
        self.wstate = _ContactState.empty(np.zeros(0, np.int64))
        self._build_neighbours()
        self.f = np.zeros((p.n, 3))
        self.tq = np.zeros((p.n, 3))
        self._forces()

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
        old = getattr(self, "pstate", None)
        if old is None:
            self.pstate = _ContactState.empty(keys)
        else:
            self.pstate, lost = old.remap(keys)
            lost = lost[old.active[lost]]
            if len(lost):   # cannot happen with skin/2 rebuilds, kept for safety
                self._emit(old, lost, old.keys[lost] // n, old.keys[lost] % n, -1, self.t)
        self.pi, self.pj = lo, hi
        self.pair_ti, self.pair_tj = self.ti[lo], self.ti[hi]
        tb, ti, tj = self.table, self.pair_ti, self.pair_tj
        self.pair_coef = np.array([tb.kn[ti, tj], tb.cn[ti, tj], tb.kt[ti, tj], tb.ct[ti, tj], tb.friction[ti, tj],
                                   tb.rolling_friction[ti, tj], r[lo] * r[hi] / (r[lo] + r[hi])]).reshape(7, -1)
        self.x_built = x.copy()
        # particles that can touch the drum before the next rebuild (they move < skin/2 until then)
        self.wall_cand = self.drum.candidates(x, r, s) if self.drum is not None else None
        self.n_builds += 1

    # ------------------------------------------------------------------ episodes
    def _emit(self, st: _ContactState, idx: np.ndarray, i, j, elem, t_end: float, open_at_end: bool = False) -> None:
        m = len(idx)
        self.ended.append({
            "i": np.broadcast_to(np.asarray(i), (m,)).astype(np.int64),
            "j": np.broadcast_to(np.asarray(j), (m,)).astype(np.int64),
            "elem": np.broadcast_to(np.asarray(elem), (m,)).astype(np.int64),
            "t_start": st.t0[idx].copy(), "t_end": np.full(m, t_end),
            "e_n": st.e_n[idx].copy(), "e_t": st.e_t[idx].copy(),
            "v_impact": st.vimp[idx].copy(), "delta_max": st.dmax[idx].copy(),
            "open_at_end": np.full(m, bool(open_at_end))})

    def pop_episodes(self) -> dict[str, np.ndarray]:
        """Finished contact episodes since the last call (raw: i, j (-1 wall), elem (-1 pair), ...)."""
        if not self.ended:
            return {k: np.zeros(0, np.int64 if k in ("i", "j", "elem") else bool if k == "open_at_end" else float)
                    for k in EPISODE_FIELDS}
        out = {k: np.concatenate([e[k] for e in self.ended]) for k in EPISODE_FIELDS}
        self.ended = []
        return out

    def active_t_start_min(self) -> float:
        """Earliest start time of a contact still going on (inf if none)."""
        t = np.inf
        for st in (self.pstate, self.wstate):
            if st.active.any():
                t = min(t, float(st.t0[st.active].min()))
        return t

    def flush_active(self) -> None:
        """End every ongoing contact now (end of the run), so its episode is reported."""
        n = self.p.n
        a = np.nonzero(self.pstate.active)[0]
        if len(a):
            self._emit(self.pstate, a, self.pi[a], self.pj[a], -1, self.t, open_at_end=True)
            self.pstate.active[a] = False
        a = np.nonzero(self.wstate.active)[0]
        if len(a):
            k = self.wstate.keys[a]
            self._emit(self.wstate, a, k // self.n_elem, -1, k % self.n_elem, self.t, open_at_end=True)
            self.wstate.active[a] = False
        del n

    # ------------------------------------------------------------------ forces
    def _forces(self) -> None:
        """Forces and torques at the current positions and half-step velocities (self.f, self.tq),
        with the contacts' episode bookkeeping and exact work."""
        p, t_prev = self.p, self.t - self.dt
        f = np.zeros((p.n, 3))
        f += p.mass[:, None] * self.g
        tq = np.zeros((p.n, 3))
        pairs = self._touching_pairs(t_prev)
        walls = self._touching_walls(t_prev)
        self.torque_drum = 0.0
        if len(pairs.c) + len(walls.pid):
            rows = self._contact_rows(pairs, walls)
            law = self._apply_law(rows)
            ft6 = self._scatter(rows, law)
            f += ft6[:, :3]
            tq += ft6[:, 3:]
            self._exact_work(rows, law, f, tq)
        self.f, self.tq = f, tq

    def _touching_pairs(self, t_prev: float) -> "_PairHits":
        """Pairs of the Verlet list in contact now; the episodes of those that separated end at t_prev."""
        x, rad = self.p.x, self.p.radius
        st = self.pstate
        pi, pj = self.pi, self.pj
        dvec = x[pi] - x[pj]
        dist = np.sqrt(np.einsum("ij,ij->i", dvec, dvec))
        delta = rad[pi] + rad[pj] - dist
        touch = delta > 0
        ended = np.nonzero(st.active & ~touch)[0]
        if len(ended):
            self._emit(st, ended, pi[ended], pj[ended], -1, t_prev)
            st.active[ended] = False
            st.shear[ended] = 0.0
        # (shear is zero for every pair not in contact: it is only accumulated in contact and reset here)
        c = np.nonzero(touch)[0]
        return _PairHits(c, pi[c], pj[c], delta[c], dvec[c] / dist[c][:, None])

    def _touching_walls(self, t_prev: float) -> "_WallHits":
        """Particle-drum contacts now, keyed by (particle, surface); the state follows the keys and the
        episodes of contacts that ended end at t_prev."""
        wst = self.wstate
        if self.drum is None:
            if len(wst.keys):      # the drum was removed: its contacts end now
                a = np.nonzero(wst.active)[0]
                self._emit(wst, a, wst.keys[a] // self.n_elem, -1, wst.keys[a] % self.n_elem, t_prev)
                self.wstate = _ContactState.empty(np.zeros(0, np.int64))
            z3 = np.zeros((0, 3))
            return _WallHits(np.zeros(0, int), np.zeros(0), z3, z3, z3)
        wc = self.drum.contacts(self.p.x, self.p.radius, self.rot, self.omega, self.wall_cand)
        keys = wc.pid.astype(np.int64) * self.n_elem + wc.elem
        order = np.argsort(keys)
        keys = keys[order]
        new_state, lost = wst.remap(keys)
        lost = lost[wst.active[lost]]
        if len(lost):
            k = wst.keys[lost]
            self._emit(wst, lost, k // self.n_elem, -1, k % self.n_elem, t_prev)
        self.wstate = new_state
        return _WallHits(wc.pid[order], wc.delta[order], wc.en[order], wc.point[order], wc.v_wall[order])

    def _contact_rows(self, pairs: "_PairHits", walls: "_WallHits") -> "_ContactRows":
        """Pair and wall contacts as one set of rows (pairs first) for one pass of the contact law.
        Walls: partner velocity = wall velocity at the contact point, no partner spin or contact
        radius; rolling uses the particle's own w and R* = R_i (LIGGGHTS' wall branch)."""
        v, w, rad = self.p.v, self.p.w, self.p.radius
        c, j, pid = pairs.c, pairs.j, walls.pid
        n_wall = len(pid)
        idx = np.concatenate([pairs.i, pid])
        delta = np.concatenate([pairs.delta, walls.delta])
        coef = np.concatenate([self.pair_coef[:, c], np.vstack([self.wall_coef[:, self.ti[pid]], rad[pid]])],
                              axis=1)                       # kn, cn, kt, ct, mu, mu_r, R*
        return _ContactRows(len(c), idx, delta, np.concatenate([pairs.en, walls.en]), rad[idx] - 0.5 * delta,
                            np.concatenate([rad[j] - 0.5 * pairs.delta, np.zeros(n_wall)]),
                            np.concatenate([v[j], walls.v_wall]), np.concatenate([w[j], np.zeros((n_wall, 3))]),
                            coef, pairs, walls)

    def _open_episodes(self, rows: "_ContactRows", vn: np.ndarray) -> None:
        """Contacts new this step start an episode (start time, impact speed); peak overlaps."""
        n_pair, st, wst, c, t = rows.n_pair, self.pstate, self.wstate, rows.pairs.c, self.t
        newp = ~st.active[c]
        if newp.any():
            cn_ = c[newp]
            st.active[cn_] = True
            st.t0[cn_] = t
            st.e_n[cn_] = 0.0
            st.e_t[cn_] = 0.0
            st.vimp[cn_] = -vn[:n_pair][newp]
            st.dmax[cn_] = 0.0
            st.shear[cn_] = 0.0
        st.dmax[c] = np.maximum(st.dmax[c], rows.delta[:n_pair])
        if len(rows.walls.pid):
            neww = ~wst.active
            if neww.any():
                wst.active[neww] = True
                wst.t0[neww] = t
                wst.vimp[neww] = -vn[n_pair:][neww]
            wst.dmax = np.maximum(wst.dmax, rows.walls.delta)

    def _apply_law(self, rows: "_ContactRows") -> "_LawResult":
        """The contact law (pygrind.contact_law) over all rows; the shear histories move on."""
        st, wst, c, n_pair = self.pstate, self.wstate, rows.pairs.c, rows.n_pair
        kn, cn = rows.coef[0], rows.coef[1]
        vi, wi = self.p.v[rows.idx], self.p.w[rows.idx]
        vn, vt = relative_velocity(vi, rows.v_j, wi, rows.w_j, rows.cr_i, rows.cr_j, rows.en)
        self._open_episodes(rows, vn)
        fn = normal_force(kn, cn, rows.delta, vn)
        ft, shear, slide = tangential_force(np.concatenate([st.shear[c], wst.shear]), vt, rows.en, self.dt,
                                            rows.coef[2], rows.coef[3], rows.coef[4], fn)
        st.shear[c] = shear[:n_pair]
        wst.shear = shear[n_pair:]
        self.totals.sliding_contact_steps += int(slide.sum())
        wrel = wi - rows.w_j
        mr = rolling_torque_cdt(wrel, rows.en, rows.coef[5], kn, rows.delta, rows.coef[6])
        return _LawResult(vn, vt, fn[:, None] * rows.en + ft, ft, mr, wrel, slide)

    def _scatter(self, rows: "_ContactRows", law: "_LawResult") -> np.ndarray:
        """Forces and torques of every row on its particles, summed per particle, (n, 6); the drum's
        torque about +y from the reactions at the wall contact points."""
        n_pair, n_rows = rows.n_pair, len(rows.idx)
        fi, mr = law.f_on_i, law.mr
        enxft = cross3(rows.en, law.ft)
        vals = np.empty((n_rows + n_pair, 6))
        vals[:n_rows, :3] = fi
        vals[:n_rows, 3:] = -rows.cr_i[:, None] * enxft + mr
        vals[n_rows:, :3] = -fi[:n_pair]
        vals[n_rows:, 3:] = -rows.cr_j[:n_pair, None] * enxft[:n_pair] - mr[:n_pair]
        if len(rows.walls.pid):
            pt, fw = rows.walls.point, fi[n_pair:]
            self.torque_drum = float(-(pt[:, 2] * fw[:, 0] - pt[:, 0] * fw[:, 2]).sum())
        return _scatter6(np.concatenate([rows.idx, rows.pairs.j]), vals, self.p.n)

    def _exact_work(self, rows: "_ContactRows", law: "_LawResult", f: np.ndarray, tq: np.ndarray) -> None:
        """The work of every contact force this step with the central velocities (module docstring)."""
        dt, n_pair, j, n_wall = self.dt, rows.n_pair, rows.pairs.j, len(rows.walls.pid)
        st, wst, c = self.pstate, self.wstate, rows.pairs.c
        vh = self.p.v + dt * f * self.inv_m[:, None]
        wh = self.p.w + dt * tq * self.inv_I[:, None]
        vw = rows.walls.v_wall
        vj2 = np.concatenate([vh[j], vw])
        wj2 = np.concatenate([wh[j], np.zeros((n_wall, 3))])
        whi = wh[rows.idx]
        vn2, vt2 = relative_velocity(vh[rows.idx], vj2, whi, wj2, rows.cr_i, rows.cr_j, rows.en)
        den = rows.coef[1] * law.vn * 0.5 * (law.vn + vn2) * dt
        det = -np.einsum("ij,ij->i", law.ft, law.vt + vt2) * (0.5 * dt)
        st.e_n[c] += den[:n_pair]
        st.e_t[c] += det[:n_pair]
        if n_wall:
            wst.e_n += den[n_pair:]
            wst.e_t += det[n_pair:]
        tot = self.totals
        tot.e_normal += float(den.sum())
        tot.e_tangential += float(det.sum())
        der = -np.einsum("ij,ij->i", law.mr, law.wrel + whi - wj2) * (0.5 * dt)
        tot.e_rolling += float(der.sum())
        self._book_by_kind(rows, law, den, det, der, vt2)
        if n_wall:
            tot.drum_work += float(np.einsum("ij,ij->i", law.f_on_i[n_pair:], vw).sum() * dt)

    def _book_by_kind(self, rows: "_ContactRows", law: "_LawResult", den, det, der, vt2) -> None:
        """Per contact kind, this step's normal, viscous, friction and rolling work (Totals.by_kind_J)."""
        ball = self.p.ptype == 1
        n_pair = rows.n_pair
        bi = ball[rows.idx]
        bj = np.concatenate([ball[rows.pairs.j], np.zeros(len(rows.idx) - n_pair, bool)])
        wall = np.arange(len(rows.idx)) >= n_pair
        n_ball = bi.astype(np.int64) + bj
        kind = np.where(wall, np.where(bi, 4, 2), np.where(n_ball == 2, 3, n_ball))
        stick = ~law.slide if law.slide is not None else np.ones(len(kind), bool)
        visc = np.where(stick, rows.coef[3] * np.einsum("ij,ij->i", law.vt, law.vt + vt2) * (0.5 * self.dt), 0.0)
        for col, e in enumerate((den, visc, det - visc, der)):
            self.totals.by_kind_J[:, col] += np.bincount(kind, e, 5)

    def elastic_energy(self) -> float:
        """Energy stored in the contact springs now (J): k_n δ²/2 + k_t |s|²/2 of every pair and wall contact."""
        tb, p = self.table, self.p
        c = np.nonzero(self.pstate.active)[0]
        i, j = self.pi[c], self.pj[c]
        dl = p.radius[i] + p.radius[j] - np.linalg.norm(p.x[i] - p.x[j], axis=1)
        ti, tj = self.ti[i], self.ti[j]
        e = 0.5 * (tb.kn[ti, tj] * dl ** 2).sum() + 0.5 * (tb.kt[ti, tj] * (self.pstate.shear[c] ** 2).sum(1)).sum()
        if self.drum is not None:
            wc = self.drum.contacts(p.x, p.radius, self.rot, self.omega)
            e += 0.5 * (tb.kn[self.ti[wc.pid], -1] * wc.delta ** 2).sum()
            if len(self.wstate.keys):
                e += 0.5 * (tb.kt[self.ti[self.wstate.keys // self.n_elem], -1] * (self.wstate.shear ** 2).sum(1)).sum()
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
        for _ in range(n):
            p.v += half * self.f * self.inv_m[:, None]
            p.w += half * self.tq * self.inv_I[:, None]
            p.x += dt * p.v
            self.nstep += 1
            self.t += dt
            self.rot, self.omega = self.drum_motion(self.t)
            disp = p.x - self.x_built
            if np.einsum("ij,ij->i", disp, disp).max() > (0.5 * self.skin) ** 2:
                self._build_neighbours()
            self._forces()
            p.v += half * self.f * self.inv_m[:, None]
            p.w += half * self.tq * self.inv_I[:, None]

    # ------------------------------------------------------------------ diagnostics
    def kinetic_energy(self) -> float:
        p = self.p
        return float(0.5 * (p.mass * np.einsum("ij,ij->i", p.v, p.v)).sum()
                     + 0.5 * (p.inertia * np.einsum("ij,ij->i", p.w, p.w)).sum())

    def half_step_kinetic_energy(self) -> float:
        """Kinetic energy with the velocities v(n+1/2) = v(n) + dt/2 F/m (the exact-balance measure)."""
        p = self.p
        vh = p.v + 0.5 * self.dt * self.f * self.inv_m[:, None]
        wh = p.w + 0.5 * self.dt * self.tq * self.inv_I[:, None]
        return float(0.5 * (p.mass * np.einsum("ij,ij->i", vh, vh)).sum()
                     + 0.5 * (p.inertia * np.einsum("ij,ij->i", wh, wh)).sum())

    def potential_energy(self) -> float:
        return float(-(self.p.mass[:, None] * self.g * self.p.x).sum())

    def n_contacts(self) -> tuple[int, int]:
        return int(self.pstate.active.sum()), int(self.wstate.active.sum())
