"""Reading the dumps: one thread per dump (file or FIFO, so two FIFOs cannot block each other), the
stream parsers, the aligner that releases frames in fixed batches once every dump has reached them,
and the resident-memory bookkeeping of a long run."""
from __future__ import annotations

import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...engine.dumpfiles import stream_parser
from .spec import KIN_ROLE, DumpSpec

READ_BYTES = 1 << 21
PIPE_BYTES = 1 << 20   # FIFO capacity asked for (Linux's pipe-max-size for an unprivileged user)
MIN_READ_BYTES = 1 << 16


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (OSError, ValueError):
        return float("nan")


#: chunks read between returns of freed heap memory to the system (`_heap_trimmer`)
TRIM_EVERY_CHUNKS = 128


def _heap_trimmer():
    """glibc's malloc_trim, or None. The extractor frees its arrays every batch, but glibc raises its
    mmap threshold as large blocks are freed (up to 32 MB), after which they come from the heap,
    whose freed pages stay resident, so the resident memory would creep with run length. Calling
    malloc_trim(0) every TRIM_EVERY_CHUNKS chunks keeps it flat at little CPU cost (measured in
    docs/validation.md, design measurements)."""
    try:
        import ctypes
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None


#: glibc mallopt parameters and the values `tune_malloc` sets: blocks up to 32 MB (glibc's largest
#: mmap threshold) come from the heap, and free() never shrinks the heap by itself (`_heap_trimmer`
#: does, every TRIM_EVERY_CHUNKS chunks)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 32 << 20
TRIM_THRESHOLD_BYTES = 1 << 30


def tune_malloc() -> bool:
    """Let glibc's heap keep the extractor's freed arrays for reuse (the extractor process's start,
    `driver.main`; True if set). Every batch allocates and frees temporaries of 0.1-10 MB; with
    glibc's defaults the heap top is trimmed as soon as more than twice the (dynamic) mmap threshold
    is free, so the next batch faults the same pages in again (~60000 minor faults and ~0.1 s of
    system time on the 975-frame base-case recording; in numpy code on 20000 rows about half the time
    of a function). With free() no longer trimming and blocks up to 32 MB taken from the heap, the
    pages stay mapped; `_heap_trimmer` still returns the free ones every TRIM_EVERY_CHUNKS chunks, so
    the resident memory stays flat (~45 MB above the default's on that recording)."""
    try:
        import ctypes
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(mallopt(M_TRIM_THRESHOLD,
                                                                                  TRIM_THRESHOLD_BYTES))


def _peak_rss_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _reader(path: Path, role: str, q: queue.Queue, stop: threading.Event, want: dict | None = None):
    """Read one dump (file or FIFO) into the queue in pieces of want[role] bytes (READ_BYTES without),
    each a bytearray filled in place by successive reads (os.readv).

    A FIFO read returns at most the pipe's content; the pieces are gathered to the wanted size so that
    the parser sees many frames per call. The extractor sets want[role] so that a piece of every dump
    holds about CHUNK_FRAMES frames (`chunk_bytes`): with one size for all, a 2 MB piece of the short
    pair dump held ~130-260 frames and one of the atoms dump 18, and the pair frames waiting for their
    atoms frames piled up (2000 frames, 150 MB, late in a 2 s run). The pipe is enlarged to PIPE_BYTES
    (from 64 kB) so that LIGGGHTS blocks less while the extractor works on a batch; root in this
    sandbox gets no more (EPERM for 16 MB).
    """
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            import fcntl
            if hasattr(fcntl, "F_SETPIPE_SZ"):
                try:
                    fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
                except OSError:
                    pass
            eof = False
            while not stop.is_set() and not eof:
                target = int(want.get(role, READ_BYTES)) if want is not None else READ_BYTES
                piece = bytearray(target)          # read into place: no join of the reads' parts
                view, n = memoryview(piece), 0
                while n < target:
                    got = os.readv(fd, [view[n:]])
                    if not got:
                        eof = True
                        break
                    n += got
                view.release()
                if n:
                    del piece[n:]
                    q.put((role, piece))
        finally:
            os.close(fd)
    except OSError as e:
        q.put((role, e))
    q.put((role, None))


def chunk_bytes(bytes_per_frame: float) -> int:
    """The reader's piece size for a dump of this mean frame size: CHUNK_FRAMES frames, within
    [MIN_READ_BYTES, READ_BYTES]."""
    return int(min(READ_BYTES, max(MIN_READ_BYTES, CHUNK_FRAMES * bytes_per_frame)))


#: frames per tracker batch: batches are cut at fixed steps (multiples of BATCH_FRAMES x every), not
#: where the reader threads happen to be, so that a run's events do not depend on thread timing (an
#: episode that spans a batch boundary is reconstructed slightly differently from one inside a batch)
BATCH_FRAMES = 32
#: frames per reader piece of every dump (`chunk_bytes`)
CHUNK_FRAMES = BATCH_FRAMES


class FrameAligner:
    """Holds parsed frames per dump until every dump has reached their step (the dumps are read by
    separate threads and arrive at different paces) and releases them in batches of `batch_steps`
    (frames with the same step // batch_steps); a dump that has ended holds nothing back."""

    def __init__(self, roles, every: int = 1, batch_frames: int = BATCH_FRAMES):
        self.pending = {r: [] for r in roles}
        self.last = {r: -1 for r in roles}
        self.every = int(every)
        self.batch_steps = int(batch_frames) * self.every

    def add(self, role, frames):
        if frames:
            self.pending[role].extend(frames)
            self.last[role] = frames[-1].step

    def ready(self, done) -> dict:
        """{role: the frames of the batches every unfinished dump has completed}, removed from pending."""
        open_ = [self.last[r] for r in self.pending if r not in done]
        limit = min(open_) if open_ else np.inf
        if open_:   # only whole batches: steps below the start of the batch the slowest dump is in
            limit = ((limit + self.every) // self.batch_steps) * self.batch_steps - 1
        out = {}
        for r, fr in self.pending.items():
            k = 0
            while k < len(fr) and fr[k].step <= limit:
                k += 1
            out[r], self.pending[r] = fr[:k], fr[k:]
        return out




@dataclass
class DumpStreams:
    """The dumps of one extraction being read: a reader thread and a stream parser per dump, the
    piece size per dump set from its mean frame size, and the aligner of their frames."""
    paths: dict
    spec: DumpSpec
    parsers: dict = field(init=False)
    aligner: FrameAligner = field(init=False)
    pieces: queue.Queue = field(init=False)           # (role, bytes | exception | None at the end)
    done: set = field(default_factory=set)              # dumps that reached their end
    errors: list = field(default_factory=list)          # read errors, "path: message"
    parse_s: float = 0.0                                 # CPU in the parsers

    def __post_init__(self):
        kin = KIN_ROLE if KIN_ROLE in self.paths else None
        self.parsers = {r: stream_parser(p, self.spec.n_columns_of(r)) for r, p in self.paths.items() if r != kin}
        if kin:       # binary (*.bin) since pygrind writes it so, text in older run folders
            self.parsers[kin] = stream_parser(self.paths[kin], len(self.spec.columns[kin]), kind="custom")
        self.aligner = FrameAligner(list(self.paths), self.spec.every)
        self.pieces = queue.Queue(maxsize=8)
        self._stop = threading.Event()
        self._want = {r: READ_BYTES for r in self.paths}   # piece size per dump
        self._seen = {r: [0, 0] for r in self.paths}       # bytes, frames parsed per dump
        self._threads = [threading.Thread(target=_reader, args=(Path(p), r, self.pieces, self._stop, self._want),
                                          daemon=True) for r, p in self.paths.items()]

    def start(self) -> None:
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._stop.set()

    def ready_batches(self):
        """Yield, after each piece read, {role: the frames every unfinished dump has reached}."""
        while len(self.done) < len(self.paths):
            role, piece = self.pieces.get()
            if piece is None:
                self.done.add(role)
                continue
            if isinstance(piece, Exception):
                self.errors.append(f"{self.paths[role]}: {piece}")
                continue
            c0 = time.process_time()
            frames = self.parsers[role].feed(piece)
            self.parse_s += time.process_time() - c0
            seen = self._seen[role]
            seen[0] += len(piece)
            seen[1] += len(frames)
            if seen[1]:
                self._want[role] = chunk_bytes(seen[0] / seen[1])
            self.aligner.add(role, frames)
            yield self.aligner.ready(self.done)

    def rest(self) -> dict:
        """The frames still held once every dump has ended."""
        return self.aligner.ready(set(self.paths))

    def close(self) -> dict:
        """{role: the parser's report} (last step, truncated frames, messages)."""
        return {r: p.close() for r, p in self.parsers.items()}
