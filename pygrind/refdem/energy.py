"""The numpy DEM's contact episodes and energy books in pygrind's one bookkeeping.

An episode is one uninterrupted contact of a pair (or of a particle and one drum surface); the engine
reports its exact dissipation (normal dashpot work, Eq. 3.4, and tangential work, see
:mod:`pygrind.refdem.engine`), the approach speed at its first step and its peak overlap.
`allocate_episodes` turns them into energy.h5 event rows with the allocation the LIGGGHTS extractor
uses (:mod:`pygrind.energy.bookkeeping`, §3.3); `refdem_balance` writes the energy books in the
LIGGGHTS runs' keys.
"""
from __future__ import annotations

import numpy as np

from ..energy.analysis import BALANCE_TOLERANCE, balance_report
from ..energy.bookkeeping import Episodes, allocate
from ..energy.store import BALANCE_KINDS, BALANCE_TERMS


def episodes_of(raw: dict[str, np.ndarray]) -> Episodes:
    """The Episodes of `RefDEM.pop_episodes()`'s raw arrays: particle ids = index + 1, a drum
    surface (j < 0) as partner id -1."""
    i, j = raw["i"], raw["j"]
    n = len(i)
    return Episodes(ida=i + 1, idb=np.where(j < 0, -1, j + 1), t_start=raw["t_start"], t_end=raw["t_end"],
                    e_n=raw["e_n"], e_t=raw["e_t"], v_imp=raw["v_impact"], dmax=raw["delta_max"],
                    open_at_end=raw["open_at_end"] if "open_at_end" in raw else np.zeros(n, bool),
                    unanchored=np.zeros(n, bool))


def allocate_episodes(raw: dict[str, np.ndarray], is_ball: np.ndarray, mass_kg: np.ndarray, ball_share_rock: float,
                      wall_share_rock: float, t_stabilized_s: float) -> dict[str, np.ndarray]:
    """Event rows of raw episodes (`RefDEM.pop_episodes()`), is_ball and mass_kg indexed by particle
    index: :func:`pygrind.energy.bookkeeping.allocate` (not sorted; the EventBuffer sorts)."""
    is_ball_by_id = np.concatenate([[False], np.asarray(is_ball, bool)])
    mass_by_id = np.concatenate([[np.inf], np.asarray(mass_kg, float)])   # id 0 is no particle
    return allocate(episodes_of(raw), is_ball_by_id, mass_by_id, ball_share_rock, wall_share_rock, t_stabilized_s)


def refdem_balance(start: dict, end: dict, tolerance: float | None = None) -> dict:
    """The `energy_balance` entry of a numpy-DEM run (the keys of the LIGGGHTS runs',
    pygrind.energy.analysis.balance_report) from two `RefDEM.energy_books()` snapshots: the exact
    per-step work of every contact kind and of the drum between them, and the change of the charge's
    kinetic, potential and stored elastic energy."""
    per_kind = end["by_kind_J"] - start["by_kind_J"]
    terms = {t: float(per_kind[:, k].sum()) for k, t in enumerate(BALANCE_TERMS)}
    terms.update(delta_kinetic=end["kinetic"] - start["kinetic"], delta_potential=end["potential"] - start["potential"],
                 delta_elastic=end["elastic"] - start["elastic"])
    by_kind = {kind: {t: float(per_kind[i, k]) for k, t in enumerate(BALANCE_TERMS)}
               for i, kind in enumerate(BALANCE_KINDS)}
    tol = BALANCE_TOLERANCE["refdem"] if tolerance is None else tolerance
    return balance_report(terms, end["drum_work"] - start["drum_work"], (start["t_s"], end["t_s"]), tol, by_kind)
