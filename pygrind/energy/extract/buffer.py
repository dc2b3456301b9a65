"""Buffered, time-ordered writing of event rows to energy.h5 (through pygrind.energy.store)."""
from __future__ import annotations

import numpy as np

from ..store import EnergyWriter, sort_events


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
