"""Pure parsers for LIGGGHTS `dump local` and `dump custom` text (no engine needed).

Frame layout written by LIGGGHTS 3.8 (both styles)::

    ITEM: TIMESTEP
    <step>
    ITEM: NUMBER OF ENTRIES          (dump local)   |  ITEM: NUMBER OF ATOMS  (dump custom)
    <n>
    ITEM: BOX BOUNDS ff ff ff
    <3 lines>
    ITEM: ENTRIES c_x[1] c_x[2] ...  (dump local)   |  ITEM: ATOMS id type ... (dump custom)
    <n rows>

`dump local` headers only say ``c_x[k]``; what each column means comes from the column map the deck
writer stores in ``deck_columns.json`` (:func:`pygrind.engine.dumps.contact_dump_lines`).

`dump custom` to a file name ending in ``.bin`` is binary (`Dump::openfile`, `DumpCustom::header_binary`,
`write_binary`; orthogonal box, no `multiproc`). Per frame, little-endian (x86 and ARM, where this runs), no padding::

    int64 step, int64 n_atoms, int32 triclinic, 6 x int32 boundary, 6 x float64 box,
    int32 size_one (columns), int32 n_chunks, then n_chunks x (int32 m, m x float64)

one chunk per MPI rank, m = rows x size_one, row-major in the dump's column order (no names: the
column map comes from the deck writer). :class:`BinaryCustomParser` reads it with `np.frombuffer`,
no text formatting on either side.

Design for speed: :class:`LocalStreamParser` takes raw bytes (a FIFO or file read in big chunks),
finds frame boundaries with `bytes.find` (C speed) and parses all rows of all complete frames in a
chunk with a single `numpy` C call; Python work per frame is a few header lookups. A truncated last
frame (the writer was killed) is reported by :meth:`LocalStreamParser.close`, not raised; malformed
input raises :class:`DumpFormatError` naming the file and the line number.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np
import pandas as pd

_TS = b"ITEM: TIMESTEP\n"
CHUNK_BYTES = 1 << 20


from ..errors import DumpFormatError  # noqa: F401  (malformed dump text; re-exported)
from .frame import SNAPSHOT_RENAME


@dataclass
class LocalFrame:
    """One `dump local` frame: step and an (n, n_columns) float array."""
    step: int
    data: np.ndarray


@dataclass
class CustomFrame:
    """One `dump custom` frame: step and {column name: array}."""
    step: int
    columns: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


@dataclass
class ParseReport:
    """What a parser saw: complete frames, and a truncated tail if the stream ended mid-frame."""
    source: str
    n_frames: int = 0
    n_rows: int = 0
    truncated_frames: int = 0
    truncated_step: int | None = None
    truncated_detail: str = ""
    last_step: int | None = None
    messages: list[str] = field(default_factory=list)

    def note_truncated(self, step: int | None, n_bytes: int) -> None:
        """The stream ended inside a frame (of `step`, if its header was readable): count, not raise."""
        self.truncated_frames += 1
        self.truncated_step = step
        self.truncated_detail = f"{self.source}: last frame (step {step}) is incomplete, {n_bytes} bytes ignored"
        self.messages.append(self.truncated_detail)


class LocalStreamParser:
    """Incremental parser of `dump local` (or `dump custom` with numeric columns) text.

    feed(bytes) -> list of complete LocalFrame; close() -> ParseReport (truncation noted there).
    n_columns: expected width (checked against every header); None takes the first header's.
    """

    def __init__(self, source: str = "<stream>", n_columns: int | None = None, kind: str = "local"):
        self.source = source
        self.ncol = n_columns
        self.buf = b""
        self.line0 = 1           # 1-based line number of buf[0] in the whole stream
        self.report = ParseReport(source)
        self.kind = kind
        self.header_names: list[str] | None = None
        self._count_key = b"ITEM: NUMBER OF ENTRIES" if kind == "local" else b"ITEM: NUMBER OF ATOMS"
        self._rows_key = b"ITEM: ENTRIES" if kind == "local" else b"ITEM: ATOMS"

    def _err(self, offset: int, msg: str):
        line = self.line0 + self.buf.count(b"\n", 0, offset)
        raise DumpFormatError(f"{self.source}, line {line}: {msg}")

    def _header(self, p: int):
        """Parse the 9 header lines at p. Returns (step, n, rows_start) or None if incomplete."""
        b = self.buf
        ends = []
        q = p
        for _ in range(9):
            e = b.find(b"\n", q)
            if e < 0:
                return None
            ends.append(e)
            q = e + 1
        if b[p:ends[0] + 1] != _TS:
            self._err(p, f"expected 'ITEM: TIMESTEP', found {b[p:ends[0]][:60]!r}")
        try:
            step = int(b[ends[0] + 1:ends[1]])
        except ValueError:
            self._err(ends[0] + 1, f"timestep {b[ends[0] + 1:ends[1]][:40]!r} is not an integer")
        if not b.startswith(self._count_key, ends[1] + 1):
            self._err(ends[1] + 1, f"expected {self._count_key.decode()!r}")
        try:
            n = int(b[ends[2] + 1:ends[3]])
        except ValueError:
            self._err(ends[2] + 1, f"row count {b[ends[2] + 1:ends[3]][:40]!r} is not an integer")
        if n < 0:
            self._err(ends[2] + 1, f"row count {n} < 0")
        if not b.startswith(b"ITEM: BOX BOUNDS", ends[3] + 1):
            self._err(ends[3] + 1, "expected 'ITEM: BOX BOUNDS'")
        if not b.startswith(self._rows_key, ends[7] + 1):
            self._err(ends[7] + 1, f"expected {self._rows_key.decode()!r}")
        names = b[ends[7] + 1 + len(self._rows_key):ends[8]].split()
        if self.ncol is None:
            self.ncol = len(names)
            self.header_names = [x.decode() for x in names]
        elif len(names) != self.ncol:
            self._err(ends[7] + 1, f"header lists {len(names)} columns, expected {self.ncol}")
        return step, n, ends[8] + 1

    def feed(self, data: bytes) -> list[LocalFrame]:
        if data:
            self.buf += data
        b = self.buf
        p = 0
        metas = []        # (step, n, start, end)
        blocks = []
        while p < len(b):
            h = self._header(p)
            if h is None:
                break
            step, n, rs = h
            if n == 0:
                re = rs
            else:
                # the n-th newline after rs ends the frame; find the next frame start as a fast path
                nxt = b.find(_TS, rs)
                if nxt >= 0:
                    re = nxt
                else:
                    cnt = b.count(b"\n", rs)
                    if cnt < n:
                        break
                    re = _nth_newline(b, rs, n) + 1   # (a partial next header may follow)
            metas.append((step, n, rs, re))
            if n:
                blocks.append(b[rs:re])
            p = re
        frames = self._parse(metas, blocks)
        self.line0 += b.count(b"\n", 0, p)
        self.buf = b[p:]
        return frames

    def _parse(self, metas, blocks) -> list[LocalFrame]:
        if not metas:
            return []
        ncol = self.ncol
        total = sum(m[1] for m in metas)
        if total:
            arr = _parse_rows(b"".join(blocks), ncol)
            if arr is None or arr.shape != (total, ncol) or not np.isfinite(arr).all():
                self._locate_bad(metas)
        else:
            arr = np.zeros((0, ncol))
        out = []
        k = 0
        for step, n, rs, re in metas:
            out.append(LocalFrame(step, arr[k:k + n]))
            k += n
        self.report.n_frames += len(metas)
        self.report.n_rows += total
        self.report.last_step = metas[-1][0]
        return out

    def _locate_bad(self, metas):
        """Slow path: find the first bad row to name its line."""
        for step, n, rs, re in metas:
            rows = self.buf[rs:re].split(b"\n")
            off = rs
            for j, row in enumerate(rows[:n]):
                toks = row.split()
                ok = len(toks) == self.ncol
                if ok:
                    try:
                        [float(t) for t in toks]
                    except ValueError:
                        ok = False
                if not ok:
                    self._err(off, f"row {j + 1} of step {step} has {len(toks)} fields "
                                   f"{row[:80]!r}; expected {self.ncol} numbers")
                off += len(row) + 1
            if len(rows) - (1 if rows and rows[-1] == b"" else 0) != n:
                self._err(rs, f"step {step} declares {n} rows but has {len(rows) - 1}")
        self._err(metas[0][2], "unparseable rows")

    def close(self) -> ParseReport:
        """End of stream: a leftover partial frame is counted as truncated (not an error)."""
        rest = self.buf.strip()
        if rest:
            step = None
            if self.buf.startswith(_TS):
                e = self.buf.find(b"\n", len(_TS))
                try:
                    step = int(self.buf[len(_TS):e if e > 0 else None])
                except ValueError:
                    step = None
            self.report.note_truncated(step, len(self.buf))
        self.buf = b""
        return self.report


_BIN_HEAD = np.dtype([("step", "<i8"), ("n", "<i8"), ("triclinic", "<i4"), ("boundary", "<i4", 6),
                      ("box", "<f8", 6), ("size_one", "<i4"), ("n_chunks", "<i4")])


class BinaryCustomParser:
    """Incremental parser of binary `dump custom` output (file name ``*.bin``), same interface as
    LocalStreamParser: feed(bytes) -> complete LocalFrame list, close() -> ParseReport.

    n_columns: expected size_one (checked on every frame); a frame whose header is implausible
    (negative counts, a triclinic box, chunk sizes that do not add up to the atom count) raises
    DumpFormatError naming the file and the byte offset.
    """

    def __init__(self, source: str = "<stream>", n_columns: int | None = None):
        self.source = source
        self.ncol = n_columns
        self.buf = b""
        self.offset0 = 0         # byte offset of buf[0] in the whole stream
        self.report = ParseReport(source)
        self._frame_bytes = 0    # size of the last complete frame (the guess for completing a partial one)

    def _err(self, offset: int, msg: str):
        raise DumpFormatError(f"{self.source}, byte {self.offset0 + offset}: {msg}")

    def _frame(self, p: int, b: bytes | None = None, base: int = 0):
        """(step, array, end) of the frame at p of b (default: buf; `base` = offset of b[0] from
        buf[0], for the error messages), or None if b ends inside it."""
        b = self.buf if b is None else b
        hs = _BIN_HEAD.itemsize
        if len(b) - p < hs:
            return None
        h = np.frombuffer(b, _BIN_HEAD, 1, p)[0]
        step, n, ncol, nch = int(h["step"]), int(h["n"]), int(h["size_one"]), int(h["n_chunks"])
        if n < 0 or step < 0 or nch < 1 or ncol < 1 or int(h["triclinic"]) != 0:
            self._err(base + p, f"not a binary dump custom frame (step {step}, atoms {n}, columns {ncol}, "
                                f"chunks {nch}, triclinic {int(h['triclinic'])})")
        if self.ncol is None:
            self.ncol = ncol
        elif ncol != self.ncol:
            self._err(base + p, f"frame of step {step} has {ncol} columns, expected {self.ncol}")
        q = p + hs
        parts = []
        for _ in range(nch):
            if len(b) - q < 4:
                return None
            m = int(np.frombuffer(b, "<i4", 1, q)[0])
            if m < 0 or m % ncol:
                self._err(base + q, f"chunk of {m} values in step {step} is not a multiple of {ncol} columns")
            q += 4
            if len(b) - q < 8 * m:
                return None
            parts.append(np.frombuffer(b, "<f8", m, q))
            q += 8 * m
        data = (np.concatenate(parts) if len(parts) > 1 else parts[0].copy()).reshape(-1, ncol)
        if len(data) != n:
            self._err(base + p, f"step {step} declares {n} atoms but its chunks hold {len(data)}")
        return step, data, q

    def _complete_partial(self, data: bytes):
        """The frame begun in buf, completed from the head of `data` (buf joined with only as much of
        data as the frame needs, not the whole piece): (frame or None, bytes of data used)."""
        take = max(self._frame_bytes - len(self.buf), 0) + 4096
        while True:
            head = self.buf + data[:take]
            fr = self._frame(0, head)
            if fr is not None or take >= len(data):
                return fr, (fr[2] - len(self.buf) if fr is not None else len(data))
            take *= 2

    def feed(self, data: bytes) -> list[LocalFrame]:
        """The complete frames of buf + data (data is parsed in place: only a frame begun in an earlier
        piece is joined)."""
        out = []
        b, p, base = self.buf, 0, 0
        if data:
            if self.buf:
                fr, used = self._complete_partial(data)
                if fr is None:                      # still partial: keep it all
                    self.buf += data
                    return out
                out.append(LocalFrame(fr[0], fr[1]))
                self._frame_bytes = fr[2]
                self.offset0 += len(self.buf)
                self.buf = b""
                b, p = data, used
            else:
                b = data
        while True:
            fr = self._frame(p, b, base)
            if fr is None:
                break
            step, arr, q = fr
            self._frame_bytes = q - p
            p = q
            out.append(LocalFrame(step, arr))
        if out:
            self.report.n_frames += len(out)
            self.report.n_rows += sum(len(f.data) for f in out)
            self.report.last_step = out[-1].step
        self.offset0 += p
        self.buf = b[p:] if p < len(b) else b""
        return out

    def close(self) -> ParseReport:
        """End of stream: a leftover partial frame is counted as truncated (not an error)."""
        if self.buf:
            step = int(np.frombuffer(self.buf, "<i8", 1, 0)[0]) if len(self.buf) >= 8 else None
            self.report.note_truncated(step, len(self.buf))
        self.buf = b""
        return self.report


def write_binary_frame(f: BinaryIO, step: int, data: np.ndarray) -> None:
    """Append one frame in LIGGGHTS' binary `dump custom` layout (one chunk), e.g. a subsampled copy."""
    data = np.ascontiguousarray(data, dtype="<f8")
    h = np.zeros(1, _BIN_HEAD)
    h["step"], h["n"], h["size_one"], h["n_chunks"] = step, len(data), data.shape[1], 1
    f.write(h.tobytes() + np.int32(data.size).tobytes() + data.tobytes())


def stream_parser(source, n_columns: int | None = None, kind: str = "local"):
    """The parser for a dump file/FIFO name: binary `dump custom` for ``*.bin``, else text."""
    if str(source).endswith(".bin"):
        return BinaryCustomParser(str(source), n_columns)
    return LocalStreamParser(str(source), n_columns, kind=kind)


def _parse_rows(text: bytes, ncol: int) -> np.ndarray | None:
    """Rows of space-separated numbers (LIGGGHTS writes a trailing space) with pandas' C reader,
    about 1.7 million 13-column rows/s here; None if the text does not parse."""
    try:
        df = pd.read_csv(io.BytesIO(text), sep=" ", header=None, usecols=range(ncol), dtype=np.float64,
                         na_filter=False, engine="c")
    except (ValueError, pd.errors.ParserError, IndexError):
        return None
    return df.to_numpy()


def _nth_newline(b: bytes, start: int, n: int) -> int:
    p = start - 1
    for _ in range(n):
        p = b.find(b"\n", p + 1)
    return p


def _open(src) -> tuple[BinaryIO, str, bool]:
    if isinstance(src, (str, Path)):
        return open(src, "rb"), str(src), True
    return src, getattr(src, "name", "<stream>"), False


def iter_local(src, n_columns: int | None = None, report: ParseReport | None = None,
               chunk_bytes: int = CHUNK_BYTES) -> Iterator[LocalFrame]:
    """Frames of a `dump local` file/stream, in order. A truncated last frame is skipped and noted
    in `report` (pass a ParseReport to receive it)."""
    f, name, own = _open(src)
    yield from _frames(f, own, LocalStreamParser(name, n_columns), chunk_bytes, report)


def read_local(src, n_columns: int | None = None) -> tuple[list[LocalFrame], ParseReport]:
    """All frames of a `dump local` file and the parse report."""
    rep = ParseReport(str(src))
    frames = list(iter_local(src, n_columns, rep))
    return frames, rep


def read_custom(src, report: ParseReport | None = None) -> Iterator[CustomFrame]:
    """Frames of a `dump custom` / `write_dump custom` file; columns named by the ATOMS header, where
    the world-frame variables of pygrind's decks (v_x ... v_vz, pygrind.engine.frame) are named x ... vz."""
    f, name, own = _open(src)
    p = LocalStreamParser(name, None, kind="custom")
    for fr in _frames(f, own, p, CHUNK_BYTES, report):
        yield CustomFrame(fr.step, {SNAPSHOT_RENAME.get(c, c): fr.data[:, k] for k, c in enumerate(p.header_names)})


def last_frame(src, need=(), error: type[Exception] = DumpFormatError, hint: str = "") -> dict[str, np.ndarray]:
    """The last complete frame of a `dump custom` / `write_dump custom` file as {column: array}, rows
    in id order. Raises `error` naming the file if it has no complete frame (`hint` says why that
    may be) or lacks a column of `need`."""
    last = None
    for last in read_custom(src):
        pass
    if last is None:
        raise error(f"{src}: no complete frame{' (' + hint + ')' if hint else ''}")
    c = last.columns
    missing = [k for k in ("id", *need) if k not in c]
    if missing:
        raise error(f"{src}: column {missing[0]!r} missing; has {sorted(c)}")
    order = np.argsort(c["id"], kind="stable")
    return {k: v[order] for k, v in c.items()}


def _frames(f: BinaryIO, own: bool, p: "LocalStreamParser", chunk_bytes: int,
            report: ParseReport | None) -> Iterator[LocalFrame]:
    """Feed a file to a stream parser chunk by chunk; fill `report` and close the file at the end."""
    try:
        while True:
            data = f.read(chunk_bytes)
            yield from p.feed(data)
            if not data:
                break
    finally:
        rep = p.close()
        if report is not None:
            report.__dict__.update(rep.__dict__)
        if own:
            f.close()


def parse_local_text(text: str | bytes, n_columns: int | None = None, source: str = "<text>"):
    """Convenience for tests: (frames, report) from dump local text."""
    b = text.encode() if isinstance(text, str) else text
    p = LocalStreamParser(source, n_columns)
    frames = p.feed(b)
    return frames, p.close()


__all__ = ["DumpFormatError", "LocalFrame", "CustomFrame", "ParseReport", "LocalStreamParser",
           "BinaryCustomParser", "stream_parser", "write_binary_frame", "last_frame", "iter_local",
           "read_local", "read_custom", "parse_local_text"]
