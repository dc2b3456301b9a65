"""The short pair layout (ids and shear history) rebuilt to the full one from the atoms dump, checked
on one frame of the base-case mill written by the real LIGGGHTS (1 rank, full layout, 1923 contacts):
tests/fixtures/liggghts_mill (pair rows as text, every atom's position, velocity, angular velocity
and radius as binary, both at step 117100, with the run's initial.dump and config)."""
from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from pygrind.config import load_config
from pygrind.energy.extract import (ExtractError, LawTable, Particles, complete_pair_frames, extract_streams,
                                    frame_kinematics, set_exact_radii)
from pygrind.engine.dumpfiles import BinaryCustomParser, LocalFrame, parse_local_text
from pygrind.engine.dumps import ATOM_COLUMNS, PAIR_COLUMNS, PAIR_SHEAR_COLUMNS, contact_dump_lines, dump_indices
from pygrind.quantities import mill_quantities

MILL = Path(__file__).parent / "fixtures" / "liggghts_mill"
SHORT = [list(PAIR_COLUMNS).index(k) for k in PAIR_SHEAR_COLUMNS]


@pytest.fixture(scope="module")
def mill(tmp_path_factory):
    ini = tmp_path_factory.mktemp("mill") / "initial.dump"
    ini.write_bytes(gzip.decompress((MILL / "base_initial.dump.gz").read_bytes()))
    cfg = load_config(MILL / "base_config.toml")
    d = mill_quantities(cfg)
    pair, rep = parse_local_text(gzip.decompress((MILL / "base_pair_full_np1.dump.gz").read_bytes()), 12)
    p = BinaryCustomParser("atoms", len(ATOM_COLUMNS))
    atoms = p.feed((MILL / "base_atoms_np1.bin").read_bytes())
    assert len(pair) == 1 and len(atoms) == 1 and pair[0].step == atoms[0].step
    return {"ini": ini, "cfg": cfg, "d": d, "pair": pair, "atoms": atoms,
            "laws": LawTable.build(d, d.dt, 10)}


def _rebuild(mill, exact=True):
    parts = Particles.from_dump(mill["ini"])
    a = mill["atoms"][0].data
    if exact:
        set_exact_radii(parts, a[:, 0], a[:, list(ATOM_COLUMNS).index("radius")])
    kin = frame_kinematics(mill["atoms"], parts)
    short = [LocalFrame(f.step, f.data[:, SHORT]) for f in mill["pair"]]
    out, dropped = complete_pair_frames(short, kin, parts, mill["laws"])
    return mill["pair"][0].data, out, dropped


def _rel(a, b):
    """Per row |a - b| / |a| (vectors: Euclidean norms)."""
    a, b = np.atleast_2d(a.T).T, np.atleast_2d(b.T).T
    return np.linalg.norm(a - b, axis=1) / np.maximum(np.linalg.norm(a, axis=1), 1e-300)


def test_short_layout_dumps_the_history_columns():
    cfg = load_config(MILL / "base_config.toml")
    d = mill_quantities(cfg)
    e = contact_dump_lines(cfg, d, d.dt, {"settle": 0, "rotate": 100}, every=10)
    pair = [ln for ln in e["dump_lines"] if ln.startswith("dump dcpair")][0]
    # LIGGGHTS' order (LIGGGHTS-NOTES): id(3) force_normal(3) force_tangential(3) history(3) delta(1);
    # the engine frame's components (x_e, y_e, z_e) = world (y, z, x) are listed in world order
    assert pair.split()[-5:] == ["c_cpgl[1]", "c_cpgl[2]", "c_cpgl[12]", "c_cpgl[10]", "c_cpgl[11]"]
    assert [dump_indices()[0][i] for i in SHORT] == dump_indices()[1] == [1, 2, 12, 10, 11]
    assert dump_indices(engine_frame=False)[1] == [1, 2, 10, 11, 12]
    assert dump_indices()[2] == [1, 3, 6, 4, 5, 9, 7, 8, 12, 10, 11, 13]
    assert e["spec"]["pair_layout"] == "shear" and e["spec"]["columns"]["contacts_pair"] == list(PAIR_SHEAR_COLUMNS)
    assert "radius" in e["spec"]["columns"]["atoms"] and e["spec"]["cylinder"]["mesh"] == 2
    facets = cfg.replace(mill={"shell_wall": "facets"})
    full = contact_dump_lines(facets, d, d.dt, {"settle": 0, "rotate": 100}, every=10, kinematics=False)
    assert full["spec"]["pair_layout"] == "full" and len(full["spec"]["columns"]["contacts_pair"]) == 12
    assert full["spec"]["cylinder"] is None and full["spec"]["shell"]["mesh"] == 0
    with pytest.raises(ValueError, match="pair_layout"):
        contact_dump_lines(facets, d, d.dt, {"settle": 0, "rotate": 100}, kinematics=False, pair_layout="shear")
    with pytest.raises(ValueError, match="atoms dump"):     # the cylinder's rows come from the atoms dump
        contact_dump_lines(cfg, d, d.dt, {"settle": 0, "rotate": 100}, kinematics=False)


def test_rebuilt_rows_equal_liggghts_rows(mill):
    A, out, dropped = _rebuild(mill)
    assert dropped == 0 and len(out) == 1
    B = out[0].data
    assert B.shape == A.shape == (len(A), 12) and len(A) > 1000
    assert np.array_equal(B[:, :2], A[:, :2]) and np.array_equal(B[:, 8:11], A[:, 8:11])
    # the dump's text has 6 significant digits: agreement to 5e-6 on every row
    assert _rel(A[:, 11], B[:, 11]).max() < 6e-6          # overlap from the positions and exact radii
    assert _rel(A[:, 2:5], B[:, 2:5]).max() < 6e-6        # normal force, k_n delta - C_n v_n
    dev_t = _rel(A[:, 5:8], B[:, 5:8])
    # tangential force: all but the rows at the stick/slip boundary, where the 6-digit shear decides
    assert np.mean(dev_t < 1e-4) > 0.999
    kt, mu = mill["laws"].kt, mill["laws"].mu
    tb = Particles.from_dump(mill["ini"]).type_by_id
    li = (tb[A[:, 0].astype(int)] - 1) * mill["laws"].n + tb[A[:, 1].astype(int)] - 1
    edge = np.abs(kt[li] * np.linalg.norm(A[:, 8:11], axis=1) / (mu[li] * np.linalg.norm(A[:, 2:5], axis=1)) - 1)
    assert np.all(edge[dev_t >= 1e-4] < 1e-4)
    # some rows slide and some stick: both branches are exercised
    slid = np.abs(np.linalg.norm(B[:, 5:8], axis=1) / (mu[li] * np.linalg.norm(B[:, 2:5], axis=1)) - 1) < 1e-9
    assert 0 < slid.sum() < len(B)


def test_initial_dump_radii_are_too_coarse_for_the_overlap(mill):
    A, out, _ = _rebuild(mill, exact=False)
    assert np.median(_rel(A[:, 11], out[0].data[:, 11])) > 1e-4


def test_frames_without_atoms_are_dropped_and_counted(mill):
    parts = Particles.from_dump(mill["ini"])
    kin = frame_kinematics(mill["atoms"], parts)
    f = mill["pair"][0]
    later = LocalFrame(f.step + 10, f.data[:, SHORT])
    out, dropped = complete_pair_frames([LocalFrame(f.step, f.data[:, SHORT]), later], kin, parts, mill["laws"])
    assert dropped == 1 and [g.step for g in out] == [f.step]


def test_radii_of_another_run_are_refused(mill):
    parts = Particles.from_dump(mill["ini"])
    a = mill["atoms"][0].data
    with pytest.raises(ExtractError, match="radii differ"):
        set_exact_radii(parts, a[:, 0], 1.01 * a[:, list(ATOM_COLUMNS).index("radius")])


def test_short_layout_without_atoms_dump_is_an_error(mill, tmp_path):
    e = contact_dump_lines(mill["cfg"], mill["d"], mill["d"].dt, {"settle": 0, "rotate": 10}, every=10, fifo=False,
                           wall=False, shell=False)
    (tmp_path / "p.dump").write_text("")
    with pytest.raises(ExtractError, match="needs the atoms"):
        extract_streams({"contacts_pair": tmp_path / "p.dump"}, e["spec"], mill["cfg"],
                        Particles.from_dump(mill["ini"]), None, mill["d"])
