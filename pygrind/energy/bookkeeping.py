"""The §3.3 bookkeeping both engines share: completed contact episodes (`Episodes`), their
allocation to rock particles as energy.h5 event rows (`allocate`) and the time-ordered writing of
those rows (`EventBuffer`).

The LIGGGHTS extractor (:mod:`pygrind.energy.extract`) and the numpy DEM (:mod:`pygrind.refdem`)
both hand their episodes to these, so the cross-check compares two engines, not two bookkeepings.
Allocation: rock-rock 50/50 (one row per rock), ball-rock ``energy.ball_share_rock`` to the rock,
rock-wall ``energy.wall_share_rock`` to the rock; ball-ball and ball-wall episodes are not stored.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .store import ALL_EVENT_COLUMNS as EVENT_COLUMNS, KIND_BALL, KIND_ROCK, KIND_WALL, EnergyWriter, sort_events

#: completed events held before they are written regardless of order (`EventBuffer`): the writer's
#: memory ceiling. A rock resting on the end cap for seconds keeps one contact open, and every event
#: after its start would otherwise wait for it
EVENT_BUFFER_ROWS = 100_000


@dataclass
class Episodes:
    """Completed contact episodes (raw, before allocation), one entry each: particle ids ida, idb
    (idb = -1 for a wall), start and end time (s), normal and tangential dissipated energy (J),
    approach speed (m/s), peak overlap (m), whether the contact was still open when the record
    ended, and (extractor only) whether its start was not anchored on a first-touch frame."""
    ida: np.ndarray
    idb: np.ndarray
    t_start: np.ndarray
    t_end: np.ndarray
    e_n: np.ndarray
    e_t: np.ndarray
    v_imp: np.ndarray
    dmax: np.ndarray
    open_at_end: np.ndarray
    unanchored: np.ndarray


def allocate(ep: Episodes, is_ball_by_id: np.ndarray, mass_by_id: np.ndarray, ball_share_rock: float,
             wall_share_rock: float, t_stab_s: float) -> dict[str, np.ndarray]:
    """Event rows (store.ALL_EVENT_COLUMNS) of the episodes, §3.3: rock-rock 50/50 (one row per
    rock), ball-rock `ball_share_rock` (0.9) to the rock, rock-wall `wall_share_rock` (documented
    choice: 1.0, the liner does not break); ball-ball and ball-wall episodes give no row.
    is_ball_by_id, mass_by_id (kg): indexed by particle id. Rows in episode order per kind (not
    sorted: `EventBuffer` sorts what it writes); energy_J_per_kg = share (e_n + e_t) / rock mass."""
    wall = ep.idb < 0
    ball_a = is_ball_by_id[ep.ida]
    ball_b = np.where(wall, False, is_ball_by_id[np.maximum(ep.idb, 0)])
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
    return {"particle_id": rock, "partner_id": np.concatenate([p[2] for p in pieces]),
            "partner_kind": np.concatenate([p[3] for p in pieces]), "t_start_s": ep.t_start[src],
            "t_end_s": ep.t_end[src], "e_normal_J": ep.e_n[src], "e_tangential_J": ep.e_t[src], "share": share,
            "energy_J": energy, "energy_J_per_kg": energy / mass_by_id[rock],
            "v_impact_m_s": ep.v_imp[src], "delta_max_m": ep.dmax[src],
            "stabilized": ep.t_start[src] >= t_stab_s, "open_at_end": ep.open_at_end[src]}


class EventBuffer:
    """Completed events wait until no open contact can produce an earlier t_start, then are written
    sorted (stable in t_start). If contacts stay open very long (resting rocks), the buffer is written
    anyway once it holds `max_rows` rows; an event completed later with a start before the last one
    written is "late": it is held aside (`late`, few: one per long contact) and merged into the table
    at the end (`merge_late`, through `store.merge_late_events`, chunk by chunk), so the file is
    time-ordered and the memory does not grow with the table.

    writer None: the rows are kept in memory (`kept`) if keep, else only counted (`n_written`)."""

    def __init__(self, writer: EnergyWriter | None, max_rows: int = EVENT_BUFFER_ROWS, keep: bool = True):
        self.w = writer
        self.parts: list[dict] = []
        self.n = 0                     # rows waiting
        self.n_written = 0             # rows written (or kept/counted without a writer)
        self.max_rows = max_rows
        self.keep = keep
        self.last_written = -np.inf
        self.out_of_order = False
        self.kept: list[dict] = []     # writer None and keep: the rows, in memory (tests)
        self.late: list[dict] = []     # writer: events older than the last written, merged at the end
        self.n_late = 0

    def add(self, ev: dict) -> None:
        if len(ev["particle_id"]):
            self.parts.append(ev)
            self.n += len(ev["particle_id"])

    def _write(self, ev):
        """Write a batch sorted by t_start_s (in memory, or only counted, without a writer)."""
        if not len(ev["particle_id"]):
            return
        t = ev["t_start_s"]
        self.n_written += len(t)
        if t[0] < self.last_written:
            self.out_of_order = True
        if self.w is None:
            self.last_written = max(self.last_written, float(t[-1]))
            if self.keep:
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
        """Write the waiting rows that start before t_safe (s; no open contact started earlier), in
        batches of at least min(20 000, max_rows / 4) rows; force: write all that wait."""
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
