"""Parsers of LIGGGHTS dump local / dump custom text, on small dumps from real LIGGGHTS 3.8 runs.

Fixtures (tests/fixtures/liggghts_impact/, made with pygrind.energy.impact, deck rock30_in.impact):
two 6.675 mm rocks, 1 m/s relative speed at 30 deg, pair/gran/local every step (12 columns), and a
rock hitting a flat mesh at 30 deg, wall/gran/local every 5 steps (wall30_every5_in.impact), and the
rock pair again on 2 MPI ranks with the per-atom kinematics dump every 4 steps written twice, binary
(`*.bin`, as the rotate deck writes it) and as text (rock30_atoms_in.impact).
"""
from pathlib import Path

import numpy as np
import pytest

from pygrind.engine.dumps import PAIR_COLUMNS, WALL_COLUMNS
from pygrind.engine.dumps import ATOM_COLUMNS
from pygrind.engine.dumpfiles import (BinaryCustomParser, DumpFormatError, LocalStreamParser, ParseReport,
                                      iter_local, parse_local_text, read_custom, read_local, stream_parser)

FIX = Path(__file__).parent / "fixtures" / "liggghts_impact"
PAIR = FIX / "rock30_pair.dump"
WALL = FIX / "wall30_every5_wall.dump"


def test_pair_dump_frames_and_columns():
    frames, rep = read_local(PAIR, 12)
    assert rep.truncated_frames == 0 and rep.n_frames == len(frames)
    steps = np.array([f.step for f in frames])
    assert steps[0] == 0 and np.all(np.diff(steps) == 1)          # every step
    rows = [f for f in frames if len(f.data)]
    # one uninterrupted contact between atoms 1 and 2
    cs = np.array([f.step for f in rows])
    assert np.all(np.diff(cs) == 1)
    data = np.concatenate([f.data for f in rows])
    assert data.shape[1] == 12 == len(PAIR_COLUMNS)
    assert set(map(tuple, data[:, :2].astype(int))) == {(1, 2)}
    assert np.all(data[:, 11] > 0)                                  # delta: only overlapping contacts
    assert data[:, 11].max() < 0.05 * 6.675e-3                      # a few % of the radius
    # normal force along the line of centres (mostly z here), tangential force perpendicular to it
    fn, ft = data[:, 2:5], data[:, 5:8]
    assert np.all(np.abs((fn * ft).sum(axis=1)) <= 1e-4 * np.linalg.norm(fn, axis=1) * np.linalg.norm(ft, axis=1)
                  + 1e-12)
    assert rep.n_rows == len(data)


def test_wall_dump_ids_every5():
    frames, rep = read_local(WALL)          # width from the header
    assert rep.n_frames == len(frames) and frames[0].data.shape[1] == 12 == len(WALL_COLUMNS)
    steps = np.array([f.step for f in frames])
    assert np.all(steps % 5 == 0) and np.all(np.diff(steps) == 5)
    data = np.concatenate([f.data for f in frames if len(f.data)])
    assert np.all(data[:, 0] == 0)                  # mesh id 0
    assert np.all(data[:, 1] == 1)                  # particle id 1
    assert np.all(data[:, 11] > 0)


def test_streaming_chunks_match_whole_file():
    raw = PAIR.read_bytes()
    ref, _ = parse_local_text(raw, 12)
    rng = np.random.default_rng(1)
    p = LocalStreamParser("chunks", 12)
    got = []
    pos = 0
    while pos < len(raw):
        k = int(rng.integers(1, 700))
        got += p.feed(raw[pos:pos + k])
        pos += k
    rep = p.close()
    assert rep.truncated_frames == 0
    assert [f.step for f in got] == [f.step for f in ref]
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a.data, b.data)


@pytest.mark.parametrize("cut", [17, 120, -3])
def test_truncated_last_frame_is_reported_not_raised(cut, tmp_path):
    raw = PAIR.read_bytes()
    frames_all, _ = read_local(PAIR, 12)
    # cut inside the last non-empty frame's rows
    last = max(i for i, f in enumerate(frames_all) if len(f.data))
    marker = f"ITEM: TIMESTEP\n{frames_all[last].step}\n".encode()
    start = raw.index(marker)
    body_end = raw.index(b"ITEM: TIMESTEP", start + 5)
    pos = body_end + cut if cut < 0 else start + cut
    p = tmp_path / "cut.dump"
    p.write_bytes(raw[:pos])
    frames, rep = read_local(p, 12)
    assert rep.truncated_frames == 1
    assert len(frames) == last                      # every complete frame before it is kept
    assert rep.last_step == frames_all[last - 1].step
    assert "incomplete" in rep.truncated_detail and str(p) in rep.truncated_detail


def test_malformed_row_names_file_and_line(tmp_path):
    lines = PAIR.read_text().splitlines(keepends=True)
    k = next(i for i, ln in enumerate(lines) if ln.startswith("1 2 "))
    bad = lines[:k] + ["1 2 oops 0 0 0 0 0 0 0 0 0\n"] + lines[k + 1:]
    p = tmp_path / "bad.dump"
    p.write_text("".join(bad))
    with pytest.raises(DumpFormatError) as e:
        read_local(p, 12)
    assert str(p) in str(e.value) and f"line {k + 1}" in str(e.value)


def test_wrong_width_and_bad_header(tmp_path):
    with pytest.raises(DumpFormatError, match="header lists 12 columns, expected 7"):
        read_local(PAIR, 7)
    p = tmp_path / "hdr.dump"
    p.write_text(PAIR.read_text().replace("ITEM: NUMBER OF ENTRIES", "ITEM: NUMBER OF THINGS", 1))
    with pytest.raises(DumpFormatError, match=r"hdr.dump, line 3"):
        read_local(p)


def test_custom_dump_named_columns():
    ini = list(read_custom(FIX / "rock30_initial.dump"))
    fin = list(read_custom(FIX / "rock30_final.dump"))
    assert len(ini) == len(fin) == 1
    c0, c1 = ini[0].columns, fin[0].columns
    assert list(c0) == ["id", "type", "radius", "mass", "x", "y", "z", "vx", "vy", "vz"]
    assert "omegay" in c1 and fin[0].step > ini[0].step
    np.testing.assert_array_equal(c0["id"], [1, 2, 3])
    # mass = rho * 4/3 pi r^3 with the rock density of the config (2.65 g/cm3 thesis default)
    rho = c0["mass"][:2] / (4 / 3 * np.pi * c0["radius"][:2] ** 3)
    assert np.allclose(rho, rho[0], rtol=1e-4) and 1000 < rho[0] < 10000
    # momentum conserved by the collision (no gravity): sum m v equal before and after
    p0 = (c0["mass"] * c0["vx"]).sum(), (c0["mass"] * c0["vz"]).sum()
    p1 = (c1["mass"] * c1["vx"]).sum(), (c1["mass"] * c1["vz"]).sum()
    assert np.allclose(p0, p1, atol=1e-9)


def test_iter_local_on_binary_stream():
    import io
    rep = ParseReport("x")
    frames = list(iter_local(io.BytesIO(PAIR.read_bytes()), 12, rep, chunk_bytes=333))
    assert rep.n_frames == len(frames) > 100


ATOMS_BIN = FIX / "rock30_atoms_every4_np2.bin"
ATOMS_TXT = FIX / "rock30_atoms_every4_np2.dump"
FIX_ATOM_COLUMNS = list(ATOM_COLUMNS)[:10]   # the fixtures predate the radius column


def _binary_frames(data: bytes, cut: int | None = None):
    p = BinaryCustomParser("atoms.bin", len(FIX_ATOM_COLUMNS))
    step = cut or len(data)
    frames = [f for k in range(0, len(data), step) for f in p.feed(data[k:k + step])]
    return frames, p.close()


def test_binary_custom_dump_equals_its_text_twin():
    frames, rep = _binary_frames(ATOMS_BIN.read_bytes())
    text = list(read_custom(ATOMS_TXT))
    assert rep.truncated_frames == 0 and rep.n_frames == len(frames) == len(text) > 30
    assert [f.step for f in frames] == [t.step for t in text] == list(range(0, 4 * len(text), 4))
    assert list(text[0].columns) == FIX_ATOM_COLUMNS          # same columns, same order
    for fb, ft in zip(frames, text):
        a = fb.data[np.argsort(fb.data[:, 0])]                # one chunk per rank: not in id order
        t = np.column_stack(list(ft.columns.values()))
        t = t[np.argsort(t[:, 0])]
        assert a.shape == (3, 10)
        # text has 6 significant digits, binary the full double
        np.testing.assert_allclose(a, t, rtol=1e-5, atol=1e-12)
    # the two rocks approach, touch and separate: relative z velocity changes sign
    vz = np.array([f.data[np.argsort(f.data[:, 0]), 6] for f in frames])
    assert vz[0, 0] - vz[0, 1] < 0 < vz[-1, 0] - vz[-1, 1]


@pytest.mark.parametrize("cut", [1, 7, 100, 349])
def test_binary_stream_in_any_chunks(cut):
    whole, _ = _binary_frames(ATOMS_BIN.read_bytes())
    parts, rep = _binary_frames(ATOMS_BIN.read_bytes(), cut)
    assert rep.truncated_frames == 0 and len(parts) == len(whole)
    for a, b in zip(parts, whole):
        assert a.step == b.step and np.array_equal(a.data, b.data)


def test_binary_truncated_tail_reported(tmp_path):
    data = ATOMS_BIN.read_bytes()
    frames, rep = _binary_frames(data[:-50])
    whole, _ = _binary_frames(data)
    assert len(frames) == len(whole) - 1
    assert rep.truncated_frames == 1 and rep.truncated_step == whole[-1].step
    assert "incomplete" in rep.truncated_detail


def test_binary_bad_input_names_file_and_byte(tmp_path):
    data = bytearray(ATOMS_BIN.read_bytes())
    with pytest.raises(DumpFormatError, match=r"atoms.bin, byte 0: frame of step 0 has 10 columns, expected 9"):
        BinaryCustomParser("atoms.bin", 9).feed(bytes(data))
    data[8:16] = np.int64(-3).tobytes()                     # a negative atom count
    with pytest.raises(DumpFormatError, match=r"atoms.bin, byte 0: not a binary dump custom frame"):
        BinaryCustomParser("atoms.bin", 10).feed(bytes(data))
    frames, _ = _binary_frames(ATOMS_BIN.read_bytes())
    data = bytearray(ATOMS_BIN.read_bytes())
    size = len(data) // len(frames)                          # every frame has 3 atoms: same size
    data[size + 8:size + 16] = np.int64(4).tobytes()        # frame 2 declares 4 atoms, holds 3
    with pytest.raises(DumpFormatError, match=rf"byte {size}: step 4 declares 4 atoms but its chunks hold 3"):
        BinaryCustomParser("atoms.bin", 10).feed(bytes(data))


@pytest.mark.parametrize("cut", [5, 100, 349])
def test_binary_bad_frame_in_a_later_piece_names_its_stream_byte(cut):
    """A frame completed from a piece's head or parsed inside a piece (the parser joins only a frame
    begun in an earlier piece) is reported at its byte in the whole stream."""
    frames, _ = _binary_frames(ATOMS_BIN.read_bytes())
    data = bytearray(ATOMS_BIN.read_bytes())
    size = len(data) // len(frames)
    bad = 3 * size
    data[bad + 8:bad + 16] = np.int64(4).tobytes()          # frame 4 declares 4 atoms, holds 3
    p = BinaryCustomParser("atoms.bin", 10)
    got = []
    with pytest.raises(DumpFormatError, match=rf"byte {bad}: step \d+ declares 4 atoms but its chunks hold 3"):
        for i in range(0, len(data), cut):
            got += p.feed(bytes(data[i:i + cut]))
    assert [f.step for f in got] == [f.step for f in frames[:3]]


def test_stream_parser_picks_by_suffix():
    assert isinstance(stream_parser(Path("post/atoms.fifo.bin"), 10), BinaryCustomParser)
    assert isinstance(stream_parser("post/contacts_pair.fifo", 12), LocalStreamParser)


def test_binary_subsample_roundtrip(tmp_path):
    from pygrind.energy.compare import subsample_dump
    whole, _ = _binary_frames(ATOMS_BIN.read_bytes())
    out = tmp_path / "atoms.every8.dump.bin"
    assert subsample_dump(ATOMS_BIN, out, 8) == len([f for f in whole if f.step % 8 == 0])
    sub, rep = _binary_frames(out.read_bytes())
    assert rep.truncated_frames == 0 and [f.step for f in sub] == [f.step for f in whole if f.step % 8 == 0]
    for a, b in zip(sub, [f for f in whole if f.step % 8 == 0]):
        assert np.array_equal(a.data, b.data)
