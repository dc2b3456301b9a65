"""Breakage during a DEM segment, decided exactly from its recorded collisions (Lee 2022, §3.3,
Fig. 3.4; §3.4.1).

The breakage rule of §3.3 only reads the collision energies a rock receives, and the DEM motion of
a cycle does not depend on which rocks have (virtually) broken: a broken rock stays in the DEM
until the cycle's regeneration (Fig. 3.5).  So the rule can be applied after the segment, in time
order, and gives exactly what an in-loop check would give:

* every stabilised collision k of a still-unbroken rock with E_k >= e_min and E_k > E_0,n has
  P_B = 1 - exp(-(E_k - E_0,n)/E_b,n) (Eq. 3.5); it breaks the rock when a seeded uniform number
  u_k < P_B (one u per event, drawn in the file's time order, so a replay is bit-reproducible);
* a broken rock gets t10 from the breaking collision, Eq. (3.13) (sign as Eq. 2.35), and leaves
  the top-size mass the moment it breaks;
* an effective collision that does not break the rock weakens it if gamma_D is set (Eqs. 3.9-3.12,
  damage from Eq. 3.10 at E_f = E_b ln(1/(1 - p_fracture)), §3.3.1).

The cycle ends at the first break that brings the unbroken top-size mass to the target
(cycle fraction of the cycle's starting top mass, or the final `until` level); collisions after
that time are discarded (the rocks are re-walked up to the end time, with the same u, so their
weakening state is the one at the end time).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..breakage.params import Material
from ..breakage.progeny import t10_from_energy
from ..breakage.weakening import damage_from_energy


@dataclass
class SegmentEvents:
    """Stabilised collisions of one DEM segment, time-ordered; rock = index into the population."""
    rock: np.ndarray        # int
    tau_s: np.ndarray       # time since the recording start (s)
    E: np.ndarray           # mass-specific energy received (J/kg)
    T_s: float              # length of the recording window (s)
    n_missing: int = 0      # rocks of the population absent from the run (lost by the DEM)

    @property
    def n(self) -> int:
        return len(self.rock)


@dataclass
class WalkResult:
    t_break_s: np.ndarray   # per rock, inf if it did not break (before t_cut)
    t10: np.ndarray         # per rock, nan if unbroken
    E_break: np.ndarray     # per rock, energy of the breaking collision (J/kg), nan if unbroken
    E0: np.ndarray          # state after the walk (weakened)
    Eb: np.ndarray
    n_effective: int        # effective collisions processed


def walk_segment(alive: np.ndarray, E0: np.ndarray, Eb: np.ndarray, ev: SegmentEvents, u: np.ndarray,
                 mat: Material, t_cut_s: float = np.inf) -> WalkResult:
    """Apply the per-collision rule (module docstring) to the events with tau <= t_cut_s.

    Vectorised over rocks: the k-th event of every rock is processed at once (a rock's events are in
    time order; different rocks do not interact)."""
    n = len(alive)
    E0 = np.asarray(E0, float).copy()
    Eb = np.asarray(Eb, float).copy()
    alive = np.asarray(alive, bool).copy()
    t_break = np.full(n, np.inf)
    t10 = np.full(n, np.nan)
    Ebrk = np.full(n, np.nan)
    sel = (ev.tau_s <= t_cut_s) & (ev.E >= mat.e_min_J_per_kg) & alive[ev.rock]
    rock, tau, E, uu = ev.rock[sel], ev.tau_s[sel], ev.E[sel], u[sel]
    order = np.lexsort((tau, rock))                 # stable in time within each rock
    rock, tau, E, uu = rock[order], tau[order], E[order], uu[order]
    counts = np.bincount(rock, minlength=n)
    start = np.concatenate(([0], np.cumsum(counts)[:-1]))
    col = np.arange(len(rock)) - start[rock]
    n_eff = 0
    K = int(counts.max()) if len(rock) else 0
    by_k = np.argsort(col, kind="stable")
    bounds = np.concatenate(([0], np.cumsum(np.bincount(col, minlength=K)))) if K else np.zeros(1, int)
    for k in range(K):
        at = by_k[bounds[k]:bounds[k + 1]]
        r, e, t, uk = rock[at], E[at], tau[at], uu[at]
        live = alive[r]
        r, e, t, uk = r[live], e[live], t[live], uk[live]
        eff = e - E0[r]
        act = eff > 0
        if not act.any():
            continue
        r, e, t, uk, eff = r[act], e[act], t[act], uk[act], eff[act]
        n_eff += len(r)
        with np.errstate(divide="ignore", invalid="ignore"):
            pb = -np.expm1(-np.where(Eb[r] > 0, eff / Eb[r], np.inf))      # Eq. (3.5)
        brk = uk < pb
        if brk.any():
            rb = r[brk]
            alive[rb] = False
            t_break[rb] = t[brk]
            Ebrk[rb] = e[brk]
            t10[rb] = t10_from_energy(e[brk], E0[rb], Eb[rb], mat.M)       # Eq. (3.13)
        if mat.gamma_D is not None and (~brk).any():
            rs, es = r[~brk], eff[~brk]
            D = damage_from_energy(es, Eb[rs], mat.gamma_D, mat.p_fracture)  # Eq. (3.10)
            Eb[rs] *= 1.0 - D                                                # Eq. (3.11)
            E0[rs] *= 1.0 - D                                                # Eq. (3.12)
    return WalkResult(t_break, t10, Ebrk, E0, Eb, n_eff)


@dataclass
class SegmentOutcome:
    reached: bool           # the top-size target was reached inside the segment
    t_end_s: float          # grinding time used from this segment (s): the end time, or T_s
    walk: WalkResult        # rocks broken up to t_end and the state at t_end
    top_t_s: np.ndarray     # times of the top-size breaks up to t_end (s, from the window start)
    top_mass_kg: np.ndarray  # unbroken top-size mass right after each of those breaks


def decide_segment(alive: np.ndarray, E0: np.ndarray, Eb: np.ndarray, mass_kg: np.ndarray, is_top: np.ndarray,
                   ev: SegmentEvents, u: np.ndarray, mat: Material, target_top_kg: float) -> SegmentOutcome:
    """Walk the segment, find the time at which the unbroken top mass first reaches target_top_kg
    (ties at that time all count), and return the state at that time (or at the window end)."""
    full = walk_segment(alive, E0, Eb, ev, u, mat)
    top0 = float(mass_kg[alive & is_top].sum())
    tb = full.t_break_s
    idx = np.flatnonzero(is_top & np.isfinite(tb))
    idx = idx[np.argsort(tb[idx], kind="stable")]
    remaining = top0 - np.cumsum(mass_kg[idx])
    hit = np.flatnonzero(remaining <= target_top_kg * (1 + 1e-12))
    if len(hit) == 0:
        return SegmentOutcome(False, float(ev.T_s), full, tb[idx], remaining)
    t_end = float(tb[idx[hit[0]]])
    cut = walk_segment(alive, E0, Eb, ev, u, mat, t_cut_s=t_end)
    upto = tb[idx] <= t_end
    return SegmentOutcome(True, t_end, cut, tb[idx][upto], remaining[upto])
