"""Allocation of episode energies to rock particles (§3.3): the event rows of energy.h5."""
from __future__ import annotations

import numpy as np

from ..store import ALL_EVENT_COLUMNS as EVENT_COLUMNS, KIND_BALL, KIND_ROCK, KIND_WALL
from .rows import Episodes
from .tables import Particles


def allocate(ep: Episodes, parts: Particles, ball_share_rock: float, wall_share_rock: float,
             t_stab_s: float, type_ball: int = 1) -> dict[str, np.ndarray]:
    """Event rows for store.EVENT_COLUMNS. §3.3: rock-rock 50/50 (one row per rock), ball-rock
    `ball_share_rock` (0.9) to the rock, rock-wall `wall_share_rock` (documented choice: 1.0, the
    liner does not break). Ball-ball and ball-wall episodes are not stored."""
    wall = ep.idb < 0
    type_a = parts.type_by_id[ep.ida]
    type_b = np.where(wall, 0, parts.type_by_id[np.maximum(ep.idb, 0)])
    ball_a, ball_b = type_a == type_ball, type_b == type_ball
    pieces = []

    def add(sel, rock, partner, kind, share):
        idx = np.nonzero(sel)[0]
        if len(idx):
            pieces.append((idx, rock[idx], partner[idx], np.full(len(idx), kind, np.int8),
                           np.full(len(idx), share)))

    rock_rock = ~wall & ~ball_a & ~ball_b
    add(rock_rock, ep.ida, ep.idb, KIND_ROCK, 0.5)
    add(rock_rock, ep.idb, ep.ida, KIND_ROCK, 0.5)
    add(~wall & ball_a & ~ball_b, ep.idb, ep.ida, KIND_BALL, ball_share_rock)
    add(~wall & ~ball_a & ball_b, ep.ida, ep.idb, KIND_BALL, ball_share_rock)
    add(wall & ~ball_a, ep.ida, np.full(len(wall), -1, np.int64), KIND_WALL, wall_share_rock)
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
