"""Contact episodes of the reference DEM -> energy.h5 event rows (allocation of §3.3).

An episode is one uninterrupted contact of a pair (or of a particle and one drum surface); the engine
reports its exact dissipation (normal dashpot work, Eq. 3.4, and tangential work, see
:mod:`pygrind.refdem.engine`), the approach speed at its first step and its peak overlap.

Allocation, as in the LIGGGHTS pipeline (:mod:`pygrind.energy.store`):
rock-rock 50/50 (two rows), ball-rock ``energy.ball_share_rock`` to the rock, rock-wall
``energy.wall_share_rock`` to the rock; ball-ball and ball-wall contacts are not stored.
"""
from __future__ import annotations

import numpy as np

from ..energy import store
from ..energy.analysis import BALANCE_TOLERANCE, balance_report
from ..energy.store import BALANCE_KINDS, BALANCE_TERMS, KIND_BALL, KIND_ROCK, KIND_WALL, EnergyWriter, sort_events

#: every event column written (the store's optional ones, e.g. open_at_end, included when it has them)
EVENT_COLUMNS = getattr(store, "ALL_EVENT_COLUMNS", store.EVENT_COLUMNS)


def allocate(raw: dict[str, np.ndarray], is_ball: np.ndarray, mass_kg: np.ndarray, ball_share_rock: float,
             wall_share_rock: float, t_stabilized_s: float) -> dict[str, np.ndarray]:
    """Event rows (EVENT_COLUMNS) from raw episodes (engine.pop_episodes()); particle ids = index + 1."""
    i, j = raw["i"], raw["j"]
    wall = j < 0
    jj = np.where(wall, 0, j)
    bi = is_ball[i]
    bj = np.where(wall, False, is_ball[jj])
    rows = []

    def rows_for(sel, rock, partner, pkind, share):
        if not np.any(sel):
            return
        rows.append(dict(rock=rock[sel], partner=partner[sel], pkind=np.full(sel.sum(), pkind, np.int8),
                         share=np.full(sel.sum(), share), src=np.nonzero(sel)[0]))

    rr = ~wall & ~bi & ~bj
    rows_for(rr, i, jj, KIND_ROCK, 0.5)
    rows_for(rr, jj, i, KIND_ROCK, 0.5)
    rows_for(~wall & bi & ~bj, jj, i, KIND_BALL, ball_share_rock)
    rows_for(~wall & ~bi & bj, i, jj, KIND_BALL, ball_share_rock)
    rows_for(wall & ~bi, i, np.full(len(i), -2), KIND_WALL, wall_share_rock)
    if not rows:
        return {c: np.zeros(0, dt) for c, dt in EVENT_COLUMNS.items()}
    rock = np.concatenate([r["rock"] for r in rows])
    partner = np.concatenate([r["partner"] for r in rows])
    src = np.concatenate([r["src"] for r in rows])
    share = np.concatenate([r["share"] for r in rows])
    pkind = np.concatenate([r["pkind"] for r in rows])
    e_n, e_t = raw["e_n"][src], raw["e_t"][src]
    energy = share * (e_n + e_t)
    out = {
        "particle_id": rock + 1, "partner_id": np.where(pkind == KIND_WALL, -1, partner + 1),
        "partner_kind": pkind, "t_start_s": raw["t_start"][src], "t_end_s": raw["t_end"][src],
        "e_normal_J": e_n, "e_tangential_J": e_t, "share": share, "energy_J": energy,
        "energy_J_per_kg": energy / mass_kg[rock], "v_impact_m_s": raw["v_impact"][src],
        "delta_max_m": raw["delta_max"][src], "stabilized": raw["t_start"][src] >= t_stabilized_s,
    }
    if "open_at_end" in EVENT_COLUMNS:
        out["open_at_end"] = raw["open_at_end"][src] if "open_at_end" in raw else np.zeros(len(src), bool)
    return sort_events(out)


class EventBuffer:
    """Holds allocated rows until no ongoing contact can still produce an earlier t_start.

    energy.h5 events are ordered by t_start, but an episode is only known when it ends; rows are
    written once their t_start precedes the earliest start among contacts still going on.
    """

    def __init__(self, writer: EnergyWriter | None):
        self.writer = writer
        self.parts: list[dict[str, np.ndarray]] = []
        self.n_written = 0

    def add(self, rows: dict[str, np.ndarray]) -> None:
        if len(rows["particle_id"]):
            self.parts.append(rows)

    def flush(self, t_safe_s: float) -> None:
        if not self.parts:
            return
        allrows = sort_events({c: np.concatenate([p[c] for p in self.parts]) for c in EVENT_COLUMNS})
        n_ok = int(np.searchsorted(allrows["t_start_s"], t_safe_s, side="left"))
        if n_ok and self.writer is not None:
            self.writer.append({c: a[:n_ok] for c, a in allrows.items()})
        self.n_written += n_ok
        rest = {c: a[n_ok:] for c, a in allrows.items()}
        self.parts = [rest] if len(rest["particle_id"]) else []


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
