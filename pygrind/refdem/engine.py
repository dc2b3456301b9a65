"""Reference DEM integrator: spheres, the deck's contact law, an analytic rotating drum, exact dissipation.

Time stepping is velocity-Verlet exactly as LIGGGHTS' ``fix nve/sphere`` orders it (§2.2, Eqs. 2.36-2.48):

    v += dt/2 F/m ;  w += dt/2 T/I ;  x += dt v          (initial_integrate)
    F, T <- contact law at x(n+1) with the half-step velocities v(n+1/2), w(n+1/2)
    v += dt/2 F/m ;  w += dt/2 T/I                       (final_integrate)

with I = 2/5 m R^2 and the time step of Eq. (3.3) (``mill_quantities(cfg).dt``).

Exact dissipation (Eq. 3.4).  The force of step n works on the central velocity
v_c(n) = (v(n-1/2) + v(n+1/2))/2, so each contact accumulates, every step it is in contact,

    e_normal     += cn vn v_c,n dt          (normal dashpot, Eq. 3.4)
    e_tangential += -F_t . v_c,t dt         (tangential force: viscous while sticking, friction
                                             while sliding)

v_c the contact-point relative velocity at the central time.  The other sinks and sources are the
rolling-friction torque (Eq. 2.49, a total), the drum's work and the O(kn v^2 dt^2) elastic residue
of a contact's first and last step; ``totals`` holds every term, so the energy balance closes.

Neighbours come from a Verlet list (cKDTree, skin VERLET_SKIN times the given skin) and a near list
(a quarter of the skin) tested every step; the contacts found, their order and their arithmetic do
not depend on which candidates are tested.  The law is :mod:`pygrind.contact_law`'s in the same
order of operations (:mod:`.contact`), so trajectories are bit for bit those of the row-per-contact
form.  The lists, the contact numbering and the array layout: docs/performance.md (the numpy DEM)."""
from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import GRAVITY_M_S2
from ..quantities import ContactTable
from .contact import dot_rows
from .walls import AnalyticDrum

G_VEC = np.array(GRAVITY_M_S2)

# ufuncs of the step, called with positional outputs (cheaper per call than out=)
_add, _sub, _mul, _div, _neg, _abs, _sqrt, _max, _gt = (np.add, np.subtract, np.multiply, np.divide, np.negative,
                                                         np.absolute, np.sqrt, np.maximum, np.greater)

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


#: fields of the contact state (rows of RefDEM's per-contact state and of _StateTable.vals): shear history
#: (3), then the episode's accumulators
SHEAR, T0, E_N, E_T, VIMP, DMAX = slice(0, 3), 3, 4, 5, 6, 7
N_STATE = 8
#: rows of the per-contact constants (RefDEM.pair_coef per pair, RefDEM.wall_coef per particle):
#: kn, cn, kt, ct, mu, mu_r, R*, R_i, R_j, the contact kind, and the derived -kt, cn/2 and mu_r kn
KN, CN, KT, CT, MU, MU_R, R_STAR, RAD_I, RAD_J, KIND, NEG_KT, HALF_CN, MUR_KN = range(13)
N_COEF = 13
#: bincount offsets of the four BALANCE_TERMS columns of Totals.by_kind_J (5 kinds each)
_KIND_OFFSETS = 5 * np.arange(4)[:, None]
#: columns of RefDEM's per-entry table (one row per entry): the constants the law uses (rows _E_COEF of
#: the per-contact constants), then i, j and the four by_kind_J bins (as floats)
_E_COEF = (KN, CN, KT, CT, MU, R_STAR, RAD_I, RAD_J, NEG_KT, HALF_CN, MUR_KN)
E_KN, E_CN, E_KT, E_CT, E_MU, E_RS, E_RI, E_RJ, E_NKT, E_HCN, E_MRKN = range(11)
E_IDX = 11


def _coef_rows(kn, cn, kt, ct, mu, mu_r, r_star, rad_i, rad_j, kind) -> np.ndarray:
    """The N_COEF rows of per-contact constants; the derived ones as the law's first operation on
    them rounds (-kt and cn * 0.5 are exact, mu_r * kn is the law's first product)."""
    return np.vstack([kn, cn, kt, ct, mu, mu_r, r_star, rad_i, rad_j, kind, -kt, 0.5 * cn, mu_r * kn])


@dataclass
class _ContactState:
    """Per-contact state aligned with a sorted key array (views into a _StateTable)."""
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

    vals (N_STATE, entries): shear history and episode accumulators (rows SHEAR .. DMAX), zero while a
    contact is off; active: the contact is on.
    """

    def __init__(self, pair_keys: np.ndarray, n: int, n_elem: int):
        self.pair_keys, self.n_pair = pair_keys, len(pair_keys)
        size = self.n_pair + n * n_elem
        self.vals = np.zeros((N_STATE, size))
        self.active = np.zeros(size, bool)

    def view(self, part: str) -> _ContactState:
        """The pair ("pair") or drum ("wall") contacts as a _ContactState of views ((m, 3) shear)."""
        sl = slice(0, self.n_pair) if part == "pair" else slice(self.n_pair, len(self.active))
        v = self.vals[:, sl]
        keys = self.pair_keys if part == "pair" else np.arange(len(self.active) - self.n_pair)
        return _ContactState(keys, v[SHEAR].T, self.active[sl], v[T0], v[E_N], v[E_T], v[VIMP], v[DMAX])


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

    The engine works on p in place: p.x becomes the transpose of a contiguous (3, n) array, p.v and
    p.w views of the engine's (6, n) velocity table (same (n, 3) values).  Arrays given to p.x, p.v
    or p.w later are taken over at the next call of step().  f and tq are (n, 3) arrays, new each
    step.

    The contacts on at the last force evaluation are kept as a list of their entries in the
    per-entry tables (the Verlet list's pairs, then every (particle, drum surface) key) and their
    state (N_STATE rows); `state`, `pstate` and `wstate` give it as a table over those entries.
    """

    def __init__(self, p: Particles, table: ContactTable, dt_s: float, drum: AnalyticDrum | None = None,
                 drum_motion: Callable[[float], tuple[float, float]] | None = None,
                 gravity=G_VEC, skin_m: float | None = None, t0_s: float = 0.0):
        if dt_s <= 0:
            raise ValueError(f"dt_s = {dt_s!r}; allowed (0, inf)")
        n = p.n
        self._n = n
        self._X = np.array(np.asarray(p.x, float).T, order="C")        # (3, n) positions
        # v (3) and w (3) as a (6, n) table, followed by as many zeros (gathered for the drum's side)
        self._VWX = np.zeros(12 * n)
        self._VW = self._VWX[:6 * n].reshape(6, n)
        self._VWhX = np.zeros(12 * n)                                   # the same at the next half step (work)
        self._VWh = self._VWhX[:6 * n].reshape(6, n)
        self._VW[:3] = np.asarray(p.v, float).T
        self._VW[3:] = np.asarray(p.w, float).T
        self._link(p)
        self.p, self.table, self.dt, self.drum = p, table, float(dt_s), drum
        self.drum_motion = drum_motion or (lambda t: (0.0, 0.0))
        self.g = np.asarray(gravity, float)
        self.t = float(t0_s)
        self.nstep = 0
        self.inv_m = 1.0 / p.mass
        self.inv_I = 1.0 / p.inertia
        self._inv6 = np.vstack([np.broadcast_to(self.inv_m, (3, n)), np.broadcast_to(self.inv_I, (3, n))])
        self._weight = np.ascontiguousarray((p.mass[:, None] * self.g).T)      # (3, n) N
        self._weight6 = np.vstack([self._weight, np.zeros((3, n))])             # forces and torques
        self._off6 = n * np.arange(6)[:, None]        # offsets of the 6 velocity/force components in (6, n)
        self._off12 = n * (3 * np.arange(2)[:, None, None, None] + np.arange(3)[:, None])   # (v|w, 1, 3, 1)
        self._ws = None                               # the contact step's workspace (_workspace)
        self._step_ws = (np.empty((3, n)), np.empty((3, n)), np.empty(n))      # step()'s arrays
        self._dv6 = np.empty((6, n))
        self.skin = float(skin_m if skin_m is not None else 0.5 * p.radius.min())
        self.ti = p.ptype - 1                         # 0-based type index into the table
        self.wall_t = table.n_types - 1
        tw, r, ti = self.wall_t, p.radius, self.ti
        self._ball = p.ptype == 1
        # per particle, the constants of its drum contacts (rows KN .. MUR_KN; R* = R_i, RAD_J unused)
        self.wall_coef = _coef_rows(table.kn[ti, tw], table.cn[ti, tw], table.kt[ti, tw], table.ct[ti, tw],
                                    table.friction[ti, tw], table.rolling_friction[ti, tw], r, r,
                                    np.zeros(n), np.where(self._ball, 4, 2))
        self.totals = Totals()
        self._bk = np.zeros((4, 5))                   # by_kind_J as it is summed (BALANCE_TERMS, kinds)
        self.totals.by_kind_J = self._bk.T
        self.ended: list[tuple] = []                  # finished contact episodes, raw (see _emit)
        self.torque_drum = 0.0                        # N m, positive opposes rotation
        self.n_builds = 0
        self.n_lifter_builds = 0                      # lifter candidates taken again for the rotation alone
        self.n_near_builds = 0                        # near lists taken (_build_near)
        self.rot, self.omega = self.drum_motion(self.t)
        self._mot_fn, self._mot_t, self._mot, self._mot_k = None, [], [], 0
        if drum is not None:
            drum.set_max_radius(float(p.radius.max()))
        n_elem = drum.n_elem if drum else 1
        self.n_elem = n_elem
        self._nn = n * n                              # the drum contacts' keys start here
        # the drum's entries of the per-entry tables: constants; i, j (6n: the zeros after the (6, n)
        # velocity table) and the by_kind_J bins; contact keys
        wp = np.arange(n * n_elem) // n_elem
        self._wall_e = self._entry_rows(self.wall_coef, np.arange(n), np.full(n, 6 * n))   # by particle
        # the row of a workspace's pad columns: no constants, i = j in the zero region, the spare bin 20
        self._pad_e = np.concatenate([np.zeros(len(_E_COEF)), [6 * n, 6 * n], np.full(4, 20)])
        self._wall_key_e = self._nn + np.arange(n * n_elem, dtype=np.int64)     # contact keys
        # the near list: pairs and wall candidates within skin2 (a quarter of the skin), taken from the
        # Verlet list and the wall candidates again whenever a particle has moved by more than skin2/2
        self._skin1 = self.VERLET_SKIN * self.skin     # the Verlet list's skin
        self._skin2 = 0.25 * self.skin
        # lifter candidates: a lifter may move by lifter_slack (the near list's: lifter_slack2) before
        # they are taken again
        self._lifter_slack, self._lifter_slack2 = 0.5 * self._skin1, 0.5 * self._skin2
        reach = drum.lifter_reach_m() if drum is not None else 0.0
        self._rot_lim = self._lifter_slack / reach if reach > 0 else np.inf
        self._rot_lim2 = self._lifter_slack2 / reach if reach > 0 else np.inf
        # the contacts on: their entries (ascending), their state after a zero column, and per entry
        # its column in that state (0: off)
        self._cent = np.zeros(0, np.intp)
        self._zcol = np.zeros((N_STATE, 1))
        self._cval = self._zcol
        self._slot = None
        self._cols = np.arange(1, 1 + 2 * n * (1 + n_elem), dtype=np.intp)
        self._build_neighbours()
        self._forces()

    def _link(self, p: Particles) -> None:
        """Point p.x, p.v and p.w at the engine's tables."""
        p.x, p.v, p.w = self._X.T, self._VW[:3].T, self._VW[3:].T
        self._linked = (p.x, p.v, p.w)

    def _adopt(self) -> None:
        """Take over arrays assigned to p.x, p.v or p.w since the last step."""
        p = self.p
        x, v, w = (np.asarray(a, float) for a in (p.x, p.v, p.w))
        self._X[:] = x.T
        self._VW[:3] = v.T
        self._VW[3:] = w.T
        self._link(p)

    # ------------------------------------------------------------------ contact state
    @property
    def state(self) -> _StateTable:
        """The state of the contacts on, as a table over the Verlet list's pairs and the drum's
        (particle, surface) keys (a snapshot: it does not follow later steps)."""
        st = _StateTable(self._pair_keys, self._n, self.n_elem)
        st.vals[:, self._cent] = self._cval[:, 1:]
        st.active[self._cent] = True
        return st

    @property
    def pstate(self) -> _ContactState:
        """State of the Verlet-list pairs (a snapshot), aligned with pi, pj."""
        return self.state.view("pair")

    @property
    def wstate(self) -> _ContactState:
        """State of the particle-drum contacts (a snapshot), one row per key particle * n_elem + surface."""
        return self.state.view("wall")

    # ------------------------------------------------------------------ neighbours
    def _build_neighbours(self) -> None:
        x, r, s = np.ascontiguousarray(self.p.x), self.p.radius, self._skin1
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
                    pr = trees[a].sparse_distance_matrix(trees[b], cut, output_type="ndarray")
                    if len(pr):
                        ii.append(groups[a][pr["i"]]); jj.append(groups[b][pr["j"]])
        if ii:
            i, j = np.concatenate(ii), np.concatenate(jj)
            lo, hi = np.minimum(i, j), np.maximum(i, j)
            xt = self._X
            dv = xt.take(lo, axis=1) - xt.take(hi, axis=1)
            d2 = dot_rows(dv, dv)
            reach = r[lo] + r[hi] + s
            keep = d2 < reach * reach * (1 + 1e-12)      # (a pair a rounding away from the skin's edge is kept)
            lo, hi = lo[keep], hi[keep]
            keys = lo.astype(np.int64) * n + hi
            order = np.argsort(keys)
            keys, lo, hi = keys[order], lo[order], hi[order]
        else:
            keys = np.zeros(0, np.int64)
            lo = hi = np.zeros(0, int)
        if self._slot is not None:       # the contacts on, by key, in the new list
            old_keys = self._key_e.take(self._cent)
            self._carry(old_keys, keys)
        self.pi, self.pj, self._pair_keys = lo, hi, keys
        self.pair_ti, self.pair_tj = self.ti[lo], self.ti[hi]
        tb, ti, tj = self.table, self.pair_ti, self.pair_tj
        bl = self._ball
        # per pair (rows KN .. MUR_KN): kn, cn, kt, ct, mu, mu_r, R*, R_i, R_j, the contact kind
        # (BALANCE_KINDS row: 0 rock-rock, 1 ball-rock, 3 ball-ball) and the derived constants
        n_ball = bl[lo].astype(int) + bl[hi]
        self.pair_coef = _coef_rows(tb.kn[ti, tj], tb.cn[ti, tj], tb.kt[ti, tj], tb.ct[ti, tj],
                                    tb.friction[ti, tj], tb.rolling_friction[ti, tj],
                                    r[lo] * r[hi] / (r[lo] + r[hi]), r[lo], r[hi],
                                    np.where(n_ball == 2, 3, n_ball)).reshape(N_COEF, -1)
        self._pair_rsum = r[lo] + r[hi]
        self._pair_fi = np.stack([lo, hi])[:, None, :] + self._off6[:3]     # (2, 3, L) into the (3, n) positions
        # per entry (the pairs, then every drum key): constants; i, j and the by_kind_J bins; the
        # contact key; the column of the contact's state (0: off)
        self._pair_e = self._entry_rows(self.pair_coef, lo, hi)
        self._key_e = np.concatenate([keys, self._wall_key_e])
        self._slot = np.zeros(len(self._key_e), np.intp)
        self._slot.put(self._cent, self._cols[:len(self._cent)])
        self.x_built = np.array(x.T)
        # drum surfaces each particle can touch before the next rebuild (it moves < skin/2 until then)
        self._surf = None
        if self.drum is not None:
            self._surf = self.drum.surface_candidates(x, r, self._margin(), self._lifter_slack, self.rot)
        self.n_builds += 1
        self._build_near()

    def _build_near(self) -> None:
        """The near list at the current positions: the Verlet list's pairs closer than R_i + R_j + skin2
        and the wall candidates within skin2/2 of their surface (lifter pairs: plus lifter_slack2)."""
        xt = self._X
        margin2 = 0.5 * self._skin2 * (1 + 1e-9) + 1e-12
        if len(self.pi):
            xx = xt.take(self._pair_fi)
            dv = xx[0] - xx[1]
            dv *= dv
            dist = dv[0] + dv[2]
            dist += dv[1]
            np.sqrt(dist, out=dist)
            near = (dist - self._pair_rsum < 2 * margin2).nonzero()[0]
        else:
            near = np.zeros(0, np.intp)
        self._near_ent = near
        self._near_fi = self._pair_fi.take(near, axis=2)
        self._near_rsum = self._pair_rsum.take(near)
        k = len(near)          # the pair test's arrays (_forces)
        self._near_ws = (np.empty((2, 3, k)), np.empty((3, k)), np.empty(k), np.empty(k), np.empty(k, bool))
        self._x2 = xt.copy()
        self._rot2 = self.rot
        self._surf2 = None
        if self._surf is not None:
            self._surf2 = self.drum.refine(self._surf, xt, margin2, self._lifter_slack2, self.rot)
        self.n_near_builds += 1

    def _refresh_near(self) -> None:
        """Take the near list again, after the Verlet list and wall candidates if a particle has moved
        too far for them (more than (skin - skin2)/2 since the rebuild; the near list adds skin2/2)
        or the drum has turned too far for the lifter candidates."""
        disp = self._X - self.x_built
        disp *= disp
        d2 = disp[0] + disp[2]
        d2 += disp[1]
        if d2.max() > (0.5 * (self._skin1 - self._skin2)) ** 2:
            self._build_neighbours()
            return
        if self._surf is not None and abs(self.rot - self._surf.lifter_rotation) > self._rot_lim - self._rot_lim2:
            self._rebuild_lifter_candidates()
        self._build_near()

    @staticmethod
    def _entry_rows(coef: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Rows of the per-entry table for constants coef (N_COEF, k) and partner indices i, j."""
        return np.ascontiguousarray(np.vstack([coef[list(_E_COEF)], i, j, coef[KIND] + _KIND_OFFSETS]).T)

    def _carry(self, old_keys: np.ndarray, keys: np.ndarray) -> None:
        """Renumber the contacts on (keys old_keys) as entries of the new Verlet list `keys`; a pair
        on that is not in it any more ends now."""
        npl, nn = len(keys), self._nn
        wall = old_keys >= nn
        pos = np.minimum(np.searchsorted(keys, old_keys), max(npl - 1, 0))
        found = wall | ((keys[pos] == old_keys) if npl else False)
        ent = np.where(wall, npl + old_keys - nn, pos)
        if not found.all():              # cannot happen with skin/2 rebuilds, kept for safety
            lost = np.nonzero(~found)[0]
            self._emit(old_keys[lost], self._cval[:, lost + 1], self.t)
            self._cval = np.concatenate([self._zcol, self._cval[:, 1:][:, found]], axis=1)
            ent = ent[found]
        self._cent = ent

    def _margin(self) -> float:
        """How far a particle may be from its position at the last rebuild (skin/2, with a rounding allowance)."""
        return 0.5 * self._skin1 * (1 + 1e-9) + 1e-12

    def _rebuild_lifter_candidates(self) -> None:
        """Take the (particle, lifter) candidates again at the current rotation (positions of the last rebuild)."""
        self.drum.lifter_candidates(self._surf, self.x_built.T, self.p.radius, self._margin() + self._lifter_slack,
                                    self.rot)
        self.n_lifter_builds += 1

    @property
    def wall_cand(self) -> np.ndarray | None:
        """Particles that may touch some drum surface before the next rebuild (None without a drum)."""
        if self._surf is None:
            return None
        sc = self._surf
        return np.unique(np.concatenate([sc.shell_pid, sc.cap_pid, sc.lif_pid]))

    # ------------------------------------------------------------------ episodes
    def _emit(self, keys: np.ndarray, vals: np.ndarray, t_end: float, open_at_end: bool = False) -> None:
        """Record the episodes of the contacts with keys `keys` and state vals (N_STATE, k) as finished at t_end."""
        self.ended.append((keys, vals, float(t_end), bool(open_at_end)))

    def pop_episodes(self) -> dict[str, np.ndarray]:
        """Finished contact episodes since the last call (raw: i, j (-1 wall), elem (-1 pair), ...)."""
        if not self.ended:
            return {k: np.zeros(0, np.int64 if k in ("i", "j", "elem") else bool if k == "open_at_end" else float)
                    for k in EPISODE_FIELDS}
        keys = np.concatenate([e[0] for e in self.ended])
        vals = np.concatenate([e[1] for e in self.ended], axis=1)
        cnt = [len(e[0]) for e in self.ended]
        n, ne = self._n, self.n_elem
        wall = keys >= self._nn
        k = np.where(wall, keys - self._nn, keys)
        who = np.vstack([np.where(wall, k // ne, k // n), np.where(wall, -1, k % n),
                         np.where(wall, k % ne, -1)]).astype(np.int64)
        out = {"i": who[0], "j": who[1], "elem": who[2], "t_start": vals[T0],
               "t_end": np.repeat([e[2] for e in self.ended], cnt), "e_n": vals[E_N], "e_t": vals[E_T],
               "v_impact": vals[VIMP], "delta_max": vals[DMAX],
               "open_at_end": np.repeat(np.array([e[3] for e in self.ended], bool), cnt)}
        self.ended = []
        return {k: out[k] for k in EPISODE_FIELDS}

    def active_t_start_min(self) -> float:
        """Earliest start time of a contact still going on (inf if none)."""
        return float(self._cval[T0, 1:].min()) if len(self._cent) else np.inf

    def flush_active(self) -> None:
        """End every ongoing contact now (end of the run), so its episode is reported."""
        if len(self._cent):
            self._emit(self._key_e.take(self._cent), self._cval[:, 1:], self.t, open_at_end=True)
            self._slot.put(self._cent, 0)
            self._cent = np.zeros(0, np.intp)
            self._cval = self._zcol

    # ------------------------------------------------------------------ forces
    def _forces(self) -> None:
        """Forces and torques at the current positions and half-step velocities (self.f, self.tq),
        with the contacts' episode bookkeeping and exact work.

        One pass over all contacts of the step: pair contacts (in Verlet-list order) then drum
        contacts (in key order), i.e. in ascending entry and contact key; their state comes from the
        contacts on at the last step (by entry; zero for a new contact)."""
        npl = len(self.pi)
        # pairs of the near list in contact: overlap and unit normal from j to i
        if len(self._near_ent):
            xx, sq, dist, delta, hit = self._near_ws
            self._X.take(self._near_fi, out=xx, mode="clip")      # (2, 3, L): x_i, x_j
            dv = _sub(xx[0], xx[1], xx[0])
            _mul(dv, dv, sq)
            _add(sq[0], sq[2], dist)
            _add(dist, sq[1], dist)
            _sqrt(dist, dist)
            _sub(self._near_rsum, dist, delta)
            c = _gt(delta, 0.0, hit).nonzero()[0]
        else:
            c = np.zeros(0, np.intp)
        npc = len(c)
        # drum contacts, in key order: overlap, normal, contact point (x, z)
        if self._surf2 is not None:
            wkey, wgeo = self.drum.touching(self._surf2, self._X, self.rot)
        else:
            wkey, wgeo = np.zeros(0, np.intp), None
        mw = len(wkey)
        m = npc + mw
        # state from the contacts on at the last step (by entry; column 0, zeros, for a new contact)
        ent = np.concatenate([self._near_ent.take(c), wkey + npl]) if mw else self._near_ent.take(c)
        if m > len(self._cols):
            self._cols = np.arange(1, 2 * m + 1, dtype=np.intp)
        w = self._workspace(m) if m else None
        cent, cval = self._cent, self._cval
        pos = w.pos[:m] if m else np.zeros(0, np.intp)
        slot = self._slot
        slot.take(ent, out=pos, mode="clip")
        new = pos == 0
        n_new = int(np.count_nonzero(new))
        slot.put(cent, 0)
        slot.put(ent, self._cols[:m])
        if m - n_new < len(cent):         # contacts that were on and are not any more end at the previous step
            ended = (slot.take(cent) == 0).nonzero()[0]
            self._emit(self._key_e.take(cent.take(ended)), cval.take(ended + 1, axis=1), self.t - self.dt)
        self._cent = ent
        self.torque_drum = 0.0
        if m:
            g4 = w.geo[0:4, :m]          # overlap, unit normal
            if npc:
                gp = g4 if not mw else np.empty((4, npc))
                delta.take(c, out=gp[0])
                t3 = np.empty((3, npc))
                t3[:] = dist.take(c)
                _div(dv.take(c, axis=1), t3, gp[1:4])
                if mw:
                    np.concatenate([gp, wgeo[0:4]], axis=1, out=g4)
            else:
                g4[...] = wgeo[0:4]
            self._contacts_step(w, ent, npc, wkey // self.n_elem, wgeo, new.nonzero()[0] if n_new else None)
        else:
            self._ft6 = np.vstack([self._weight, np.zeros((3, self._n))])
            self.f, self.tq = self._ft6[:3].T, self._ft6[3:].T
            self._kick = None
            self._cval = self._zcol

    def _workspace(self, m: int) -> SimpleNamespace:
        """The contact step's arrays for m contacts (_make_workspace): the last ones if they have m to
        m + 24 columns, else new ones with m + 8."""
        ws = self._ws
        if ws is None or ws.C < m or ws.C > m + 24:
            ws = self._ws = _make_workspace(m + 8, self._pair_e.shape[1], self._n)
        return ws

    def _contacts_step(self, w: SimpleNamespace, ent: np.ndarray, npc: int, wpid: np.ndarray, wgeo: np.ndarray | None,
                       new: np.ndarray | None) -> None:
        """The contact law over all contacts (npc pairs, then the drum's, of particles wpid; entries ent;
        overlap and normal in rows 0-3 of the workspace's geo, the drum contacts' rows of
        AnalyticDrum.touching in wgeo; their state in columns w.pos of the last step's state; new: the
        contacts that start now), the
        resulting forces and torques (self.f, self.tq), the drum torque, and each contact's episode
        state (self._cval) and exact work (module docstring).

        The arithmetic is pygrind.contact_law's (.contact's (3, m) form), each operation in the same
        order; vectors are (3, m) arrays, and a per-contact factor of a vector is first copied into
        the three rows of a (3, m) scratch array so that every operation works on contiguous arrays of
        one shape (numpy's fast path).  The arrays are those of a workspace of C >= m columns, made
        once with all their views; columns m.. are neutral (no overlap, zero state and velocities,
        indices into the zero region and into a spare by_kind_J bin) and nothing is read from them."""
        mul, add, sub = _mul, _add, _sub
        dt, tot, n = self.dt, self.totals, self._n
        m = len(ent)
        mw = m - npc
        # per-contact constants and indices, geometry and state; the pad columns neutral
        rows_e = w.rows_e
        if npc:
            self._pair_e.take(ent[:npc], axis=0, out=rows_e[:npc], mode="clip")
        if mw:
            self._wall_e.take(wpid, axis=0, out=rows_e[npc:m], mode="clip")
        if w.dirty > m:                                          # columns m.. a larger step left behind
            rows_e[m:w.dirty] = self._pad_e
            w.geo[0:4, m:w.dirty] = 0.0
            w.pos[m:w.dirty] = 0
        w.dirty = m
        coef = w.coef
        np.copyto(coef, rows_e.T)
        idx = w.idx
        np.copyto(idx, w.coef_idx, casting="unsafe")
        fi = w.fi
        add(w.ij, self._off12, fi)                               # (v|w, i|j, 3, C) flat indices into (6, n) tables
        vw = w.vw
        self._VWX.take(fi, out=vw, mode="clip")                  # v, w of the i and the j sides
        geo = w.geo
        geo[4:6] = w.geo_12
        delta, en, en5 = w.delta, w.en, w.en5
        rows = w.rows
        self._cval.take(w.pos, axis=1, out=rows, mode="clip")
        if mw:                                                   # the drum's side: the wall velocity
            ptx, ptz = wgeo[4], wgeo[5]
            vwall = vw[0, 1]
            mul(ptz, -self.omega, vwall[0, npc:m])
            mul(ptx, self.omega, vwall[2, npc:m])
        hd = mul(delta, 0.5, w.hd)
        cri = sub(w.c_ri, hd, w.cri)                             # contact radii R - delta/2 (0 on the drum's side)
        crj = sub(w.c_rj, hd, w.crj)
        crj[npc:m] = 0.0
        cr = w.cr
        cr[0] = cri
        cr[1] = crj
        t3, t30, t31, t32 = w.t3, w.t30, w.t31, w.t32
        vt = w.vt
        vn = self._relative_velocity_ws(w, vw, w.vn, vt)
        if new is not None:                                      # a new contact starts an episode
            rows[T0].put(new, self.t)
            rows[VIMP].put(new, _neg(vn.take(new)))
        dmax = w.r_dmax
        _max(dmax, delta, out=dmax)
        fn = mul(w.c_kn, delta, w.fn)
        sub(fn, mul(w.c_cn, vn, w.tmp1), fn)
        # tangential force, Eq. (2.40), and the shear history (contact.tangential_force_rows)
        s = w.r_shear
        mul(vt, dt, t3)
        add(s, t3, s)
        mul(s, en, t3)
        sn = add(t30, t32, w.sn)
        add(sn, t31, sn)
        t3[...] = sn
        mul(t3, en, t3)
        sub(s, t3, s)
        mul(s, s, t3)
        spring = add(t30, t31, w.spring)
        add(spring, t32, spring)
        _sqrt(spring, spring)
        mul(spring, w.c_kt, spring)
        cap = _abs(fn, w.cap)
        mul(cap, w.c_mu, cap)
        slide = _gt(spring, cap, w.slide)
        scale = w.scale
        scale[...] = 1.0
        _div(cap, spring, out=scale, where=slide)
        ct_eff = np.where(slide, 0.0, w.c_ct)
        ft5, ft = w.ft5, w.ft
        t3[...] = mul(w.c_nkt, scale, w.tmp1)
        mul(t3, s, ft)
        t3[...] = ct_eff
        mul(t3, vt, t3)
        sub(ft, t3, ft)
        w.ft_35[...] = w.ft_02
        t3[...] = scale
        mul(s, t3, s)
        tot.sliding_contact_steps += int(np.count_nonzero(slide))
        # rolling torque, Eq. (2.49) (contact.rolling_torque_rows); mneg = -M_r
        wrel = sub(w.w_i, w.w_j, w.wrel)
        mul(wrel, wrel, t3)
        wmag = add(t30, t32, w.wmag)
        add(wmag, t31, wmag)
        _sqrt(wmag, wmag)
        torque = mul(w.c_mrkn, delta, w.torque)
        mul(torque, w.c_rs, torque)
        rs = w.rs
        rs[...] = 0.0
        _div(torque, wmag, out=rs, where=_gt(wmag, 0.0, w.spin))
        mneg = w.mneg
        t3[...] = rs
        mul(t3, wrel, mneg)
        mul(mneg, en, t3)
        mn = add(t30, t32, w.mn)
        add(mn, t31, mn)
        t3[...] = mn
        mul(t3, en, t3)
        sub(mneg, t3, mneg)
        # forces and torques on i (all contacts) and on j (pairs; the drum's side goes to the zeros
        # after the table), summed per particle; the layout of fi
        vals, f_on_i = w.vals, w.f_on_i
        t3[...] = fn
        mul(t3, en, f_on_i)
        add(f_on_i, ft, f_on_i)
        _neg(f_on_i, w.f_on_j)
        enxft = w.enxft
        e0 = enxft[0]
        mul(w.en_14, w.ft_25, e0)                                # en x ft, as contact.cross_rows
        mul(w.en_25, w.ft_14, t3)
        sub(e0, t3, e0)
        enxft[1] = e0
        tq = w.tq
        mul(_neg(cr, w.ncr), enxft, tq)                          # -cr_i en x ft, -cr_j en x ft
        sub(w.tq_i, mneg, w.tq_i)
        add(w.tq_j, mneg, w.tq_j)
        if mw:                                                   # torque of the wall forces about the axis
            fx, fz = f_on_i[0, npc:m], f_on_i[2, npc:m]
            drum = np.empty((2, mw))
            mul(ptz, fx, drum[0])
            sub(drum[0], mul(ptx, fz), drum[0])
            mul(fx, vwall[0, npc:m], drum[1])                    # F . v_wall (v_wall has no y component)
            add(drum[1], mul(fz, vwall[2, npc:m]), drum[1])
            dsum = drum.sum(axis=1)
            self.torque_drum = float(-dsum[0])
        ft6 = np.bincount(w.fi_flat, w.vals_flat, 12 * n)
        f6 = add(self._weight6, ft6[:6 * n].reshape(6, n))
        self._ft6 = f6
        self.f, self.tq = f6[:3].T, f6[3:].T
        # the half kick dt/2 F/m of final_integrate (and of the next initial_integrate), and the central
        # velocities v(n+1/2) = v(n-1/2) + dt F/m (dt F/m is twice the half kick: scaling by 2 is exact)
        kick = mul(f6, 0.5 * dt)
        mul(kick, self._inv6, kick)
        self._kick = kick
        add(self._VW, add(kick, kick, self._dv6), self._VWh)
        vwh = w.vwh
        self._VWhX.take(fi, out=vwh, mode="clip")
        if mw:
            vwh[0, 1, :, npc:m] = vwall[:, npc:m]
        vt2 = w.vt2
        vn2 = self._relative_velocity_ws(w, vwh, w.vn2, vt2)
        # dot products of ft and vt with vt + vt2, and of -M_r with wrel + wh_i - wh_j
        vts = add(vt2, vt, vt2)
        wsum = add(wrel, vwh[1, 0], w.wsum)
        sub(wsum, vwh[1, 1], wsum)
        mul(ft, vts, t3)
        d_ft = add(t30, t32, w.d_ft)
        add(d_ft, t31, d_ft)
        mul(vt, vts, t3)
        d_vt = add(t30, t32, w.d_vt)
        add(d_vt, t31, d_vt)
        mul(mneg, wsum, t3)
        d_mr = add(t30, t32, w.d_mr)
        add(d_mr, t31, d_mr)
        # rows: normal, tangential viscous, tangential friction, rolling (BALANCE_TERMS), all tangential
        work, w0, w1, w2, w3, w4 = w.work, w.w0, w.w1, w.w2, w.w3, w.w4
        mul(w.c_hcn, vn, w0)
        add(vn2, vn, vn2)
        mul(w0, vn2, w0)
        mul(w0, dt, w0)
        mul(d_ft, -0.5 * dt, w4)
        mul(ct_eff, d_vt, w1)
        mul(w1, 0.5 * dt, w1)
        mul(d_mr, 0.5 * dt, w3)
        sub(w4, w1, w2)
        add(w.r_en, w0, w.r_en)
        add(w.r_et, w4, w.r_et)
        wsums = work[:, :m].sum(axis=1)
        tot.e_normal += float(wsums[0])
        tot.e_tangential += float(wsums[4])
        tot.e_rolling += float(wsums[3])
        bins = np.bincount(w.kind_flat, w.work4_flat, 21)[:20].reshape(4, 5)
        bk = self._bk
        if tot.by_kind_J.base is bk:
            add(bk, bins, bk)
        else:                                                    # (by_kind_J given from outside)
            tot.by_kind_J += bins.T
        if mw:
            tot.drum_work += float(dsum[1] * dt)
        self._cval = np.concatenate([self._zcol, rows[:, :m]], axis=1)

    @staticmethod
    def _relative_velocity_ws(w: SimpleNamespace, vw: np.ndarray, vn: np.ndarray, vt: np.ndarray) -> np.ndarray:
        """:func:`.contact.relative_velocity_rows` with the operations in the same order, on the
        workspace w: vw (2, 2, 3, C) velocities (vw[0]) and spins (vw[1]) of the i and the j sides,
        contact radii w.cr, normals w.en5 (rows x, y, z, x, y).  Writes vn (C,) and vt (3, C)."""
        mul, add, sub = _mul, _add, _sub
        t3 = w.t3
        mul(w.cr, vw[1], w.wc)                  # cr_i w_i, cr_j w_j
        w03 = w.w5_03
        add(w.wc0, w.wc1, w03)
        w.w5_35[...] = w.w5_02
        vrel = sub(vw[0, 0], vw[0, 1], w.vrel)
        x = mul(w.w5_14, w.en_25, w.xx)         # (cr_i w_i + cr_j w_j) x en, as contact.cross_rows
        mul(w.w5_25, w.en_14, t3)
        sub(x, t3, x)
        sub(vrel, x, vrel)
        en = w.en
        mul(vrel, en, t3)
        add(w.t30, w.t32, vn)
        add(vn, w.t31, vn)
        t3[...] = vn
        mul(t3, en, vt)
        sub(vrel, vt, vt)
        return vn


    def elastic_energy(self) -> float:
        """Energy stored in the contact springs now (J): k_n δ²/2 + k_t |s|²/2 of every pair and wall contact."""
        tb, p = self.table, self.p
        st = self.state
        pst, wst = st.view("pair"), st.view("wall")
        c = np.nonzero(pst.active)[0]
        i, j = self.pi[c], self.pj[c]
        dl = p.radius[i] + p.radius[j] - np.linalg.norm(p.x[i] - p.x[j], axis=1)
        ti, tj = self.ti[i], self.ti[j]
        e = 0.5 * (tb.kn[ti, tj] * dl ** 2).sum() + 0.5 * (tb.kt[ti, tj] * (pst.shear[c] ** 2).sum(1)).sum()
        if self.drum is not None:
            wc = self.drum.contacts(p.x, p.radius, self.rot, self.omega)
            e += 0.5 * (tb.kn[self.ti[wc.pid], -1] * wc.delta ** 2).sum()
            # (the shear of a drum contact is zero while it is off)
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
        lx, lv, lw = self._linked
        if p.x is not lx or p.v is not lv or p.w is not lw:
            self._adopt()
        lim = (0.5 * self._skin2) ** 2
        x, vw = self._X, self._VW
        v = vw[:3]
        lifters = self._surf is not None and self.drum.has_lifters
        add, mul = _add, _mul
        dx, disp, d2 = self._step_ws
        d0, d1, d2_ = disp
        kick = self._half_kick()                      # (checks f and tq; inside the loop they are the engine's)
        for _ in range(n):
            add(vw, kick, vw)
            add(x, mul(v, dt, dx), x)
            self.nstep += 1
            self.t += dt
            self.rot, self.omega = self._motion(self.t)
            _sub(x, self._x2, disp)
            mul(disp, disp, disp)
            add(d0, d2_, d2)
            add(d2, d1, d2)
            if d2.max() > lim or (lifters and abs(self.rot - self._rot2) > self._rot_lim2):
                self._refresh_near()
            self._forces()
            kick = self._kick
            if kick is None:
                kick = self._half_kick()
            add(vw, kick, vw)

    #: the Verlet list's skin in units of the given skin (the near list's is a quarter of the given skin)
    VERLET_SKIN = 1.5
    #: steps of drum motion taken ahead at once (_motion)
    MOTION_AHEAD = 64

    def _motion(self, t: float) -> tuple[float, float]:
        """drum_motion(t), taken for the next MOTION_AHEAD steps at once (the times as step() reaches
        them), so that the drum prepares its lifter faces for those rotations in one go."""
        k = self._mot_k
        if k < len(self._mot_t) and self._mot_t[k] == t and self._mot_fn is self.drum_motion:
            self._mot_k = k + 1
            return self._mot[k]
        ts, tt = [], t
        for _ in range(self.MOTION_AHEAD):
            ts.append(tt)
            tt += self.dt
        self._mot_fn, self._mot_t, self._mot_k = self.drum_motion, ts, 1
        self._mot = [self.drum_motion(x) for x in ts]
        rots = [r for r, _ in self._mot]
        if self.drum is not None and self.drum.has_lifters and rots[0] != rots[-1]:
            self.drum.prepare_segments(np.array(rots))
        return self._mot[0]

    def _half_kick(self) -> np.ndarray:
        """dt/2 F/m and dt/2 T/I of the current forces and torques, (6, n)."""
        f6 = self._ft6
        if self.f.base is not f6 or self.tq.base is not f6:      # (f or tq given from outside)
            f6 = self._ft6 = np.vstack([self.f.T, self.tq.T])
            self._kick = None
        if self._kick is None:
            kick = f6 * (0.5 * self.dt)
            kick *= self._inv6
            self._kick = kick
        return self._kick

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
        npair = int(np.count_nonzero(self._cent < len(self.pi)))
        return npair, len(self._cent) - npair


def _make_workspace(C: int, n_cols: int, n: int) -> SimpleNamespace:
    """The arrays of RefDEM._contacts_step for C contacts and their views (names as used there)."""
    e, f = np.empty, float
    w = SimpleNamespace(C=C, dirty=C)             # columns up to dirty may hold a step's values (pads are reset)
    w.rows_e = e((C, n_cols))
    w.coef = e((n_cols, C))
    for name, col in (("c_kn", E_KN), ("c_cn", E_CN), ("c_kt", E_KT), ("c_ct", E_CT), ("c_mu", E_MU), ("c_rs", E_RS),
                      ("c_ri", E_RI), ("c_rj", E_RJ), ("c_nkt", E_NKT), ("c_hcn", E_HCN), ("c_mrkn", E_MRKN)):
        setattr(w, name, w.coef[col])
    w.coef_idx = w.coef[E_IDX:]
    w.idx = e((6, C), np.intp)
    w.ij = w.idx[0:2].reshape(1, 2, 1, C)
    w.kind_flat = w.idx[2:6].reshape(-1)
    w.fi = e((2, 2, 3, C), np.intp)
    w.fi_flat = w.fi.reshape(-1)
    w.vw, w.vwh = e((2, 2, 3, C)), e((2, 2, 3, C))
    w.w_i, w.w_j = w.vw[1, 0], w.vw[1, 1]
    w.geo = e((6, C))
    w.delta, w.en, w.en5, w.geo_12 = w.geo[0], w.geo[1:4], w.geo[1:6], w.geo[1:3]
    w.en_14, w.en_25 = w.geo[2:5], w.geo[3:6]               # rows 1-3 and 2-4 of en5
    w.pos = e(C, np.intp)
    w.rows = e((N_STATE, C))
    w.r_shear, w.r_dmax, w.r_en, w.r_et = w.rows[SHEAR], w.rows[DMAX], w.rows[E_N], w.rows[E_T]
    for name in ("hd", "cri", "crj", "vn", "vn2", "fn", "tmp1", "sn", "spring", "cap", "scale", "ct_eff", "wmag",
                 "torque", "rs", "mn", "d_ft", "d_vt", "d_mr"):
        setattr(w, name, e(C))
    w.slide, w.spin = e(C, bool), e(C, bool)
    w.cr, w.ncr = e((2, 3, C)), e((2, 3, C))
    w.t3 = e((3, C))
    w.t30, w.t31, w.t32 = w.t3
    w.w5 = e((5, C))
    w.w5_03, w.w5_35, w.w5_02, w.w5_14, w.w5_25 = w.w5[0:3], w.w5[3:5], w.w5[0:2], w.w5[1:4], w.w5[2:5]
    w.wc = e((2, 3, C))
    w.wc0, w.wc1 = w.wc
    for name in ("vrel", "xx", "vt", "vt2", "wrel", "mneg", "wsum"):
        setattr(w, name, e((3, C)))
    w.ft5 = e((5, C))
    w.ft, w.ft_35, w.ft_02, w.ft_14, w.ft_25 = w.ft5[0:3], w.ft5[3:5], w.ft5[0:2], w.ft5[1:4], w.ft5[2:5]
    w.vals = e((2, 2, 3, C))
    w.vals_flat = w.vals.reshape(-1)
    w.f_on_i, w.f_on_j, w.tq = w.vals[0, 0], w.vals[0, 1], w.vals[1]
    w.tq_i, w.tq_j = w.vals[1, 0], w.vals[1, 1]
    w.enxft = e((2, 3, C))
    w.work = e((5, C))
    w.w0, w.w1, w.w2, w.w3, w.w4 = w.work
    w.work4_flat = w.work[0:4].reshape(-1)
    return w

