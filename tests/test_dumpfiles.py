"""Parsers of LIGGGHTS dump local / dump custom text, on small dumps from real LIGGGHTS 3.8 runs.

Fixtures (tests/fixtures/liggghts_impact/, made with pygrind.energy.impact, deck rock30_in.impact):
two 6.675 mm rocks, 1 m/s relative speed at 30 deg, pair/gran/local every step (12 columns), and a
rock hitting a flat mesh at 30 deg, wall/gran/local every 5 steps (wall30_every5_in.impact).
"""
from pathlib import Path

import numpy as np
import pytest

from pygrind.energy.dumps import PAIR_COLUMNS, WALL_COLUMNS
from pygrind.engine.dumpfiles import (DumpFormatError, LocalStreamParser, iter_local, parse_local_text,
                                      read_custom, read_local)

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
    rep_holder = type("R", (), {})()
    from pygrind.engine.dumpfiles import ParseReport
    rep = ParseReport("x")
    frames = list(iter_local(io.BytesIO(PAIR.read_bytes()), 12, rep, chunk_bytes=333))
    assert rep.n_frames == len(frames) > 100
    del rep_holder
