"""The extractor over a committed slice of real LIGGGHTS dumps gives bit-identical events.

tests/fixtures/extract_slice/ holds a short default-mode run (1 rank, 304 frames of the short pair
dump, the wall dump and the binary atoms dump, with its initial.dump, config.toml and
deck_columns.json; made by make_slice.py there) and the events energy.h5 held when it was made.
Any change to the extractor that moves a bit of an event (order included) fails here; a deliberate
change of the physics regenerates the expected file with make_slice.py and says why in its commit.
"""
from __future__ import annotations

import json
import lzma
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pygrind.energy.extract import extract_run
from pygrind.energy.store import load_energy

SLICE = Path(__file__).parent / "fixtures" / "extract_slice"
EXPECTED_EVENTS = SLICE / "expected_events.npz"
EXPECTED_ATTRS = SLICE / "expected_attrs.json"
#: energy.h5 attributes and extractor statistics that depend on the dumps only (not on timing)
ATTR_KEYS = ("complete", "n_events", "n_frames", "truncated_frames", "unanchored_slip_contacts",
             "t_stabilization_s", "t_record_end_s", "dt_s", "sample_every_steps", "mode")
STAT_KEYS = ("rows", "unanchored_slip_contacts", "normal_fit_fallbacks", "vt_check_rows",
             "vt_check_agree_fraction", "vt_check_agree_by_role", "pair_frames_without_atoms",
             "secondary_wall_rows", "late_events_merged", "open_contacts_max", "errors", "messages")


def materialize(dst: Path) -> Path:
    """The slice as a run folder at dst: the dumps decompressed under the spec's names (regular
    files where the runner would make FIFOs; the extractor reads either)."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("deck_columns.json", "config.toml"):
        shutil.copy(SLICE / name, dst / name)
    for src in (SLICE / "post").glob("*.xz"):
        (dst / "post").mkdir(exist_ok=True)
        with lzma.open(src, "rb") as f, open(dst / "post" / src.name[:-3], "wb") as g:
            shutil.copyfileobj(f, g)
    return dst


def summary(run_dir: Path) -> tuple[dict, dict]:
    """(events columns in file order, the dump-determined attributes and statistics) of energy.h5."""
    data = load_energy(run_dir / "energy.h5")
    attrs = {k: data.attrs[k] for k in ATTR_KEYS}
    stats = json.loads(data.attrs["extract_stats"])
    attrs.update({f"stats.{k}": stats[k] for k in STAT_KEYS})
    return {c: np.asarray(v) for c, v in data.events.items()}, json.loads(json.dumps(attrs, default=_plain))


def _plain(x):
    return x.item() if hasattr(x, "item") else str(x)


def write_expected(work: Path | None = None) -> None:
    """Run the extractor of this tree over the slice and store its result as the expectation."""
    import tempfile
    run_dir = materialize(Path(work or tempfile.mkdtemp(prefix="extract_slice_")) / "run")
    extract_run(run_dir)
    events, attrs = summary(run_dir)
    np.savez_compressed(EXPECTED_EVENTS, **events)
    EXPECTED_ATTRS.write_text(json.dumps(attrs, indent=1, sort_keys=True) + "\n")


def assert_matches_expected(run_dir: Path) -> None:
    events, attrs = summary(run_dir)
    want = np.load(EXPECTED_EVENTS)
    assert list(events) == list(want.files)
    for c in want.files:
        assert events[c].dtype == want[c].dtype, c
        assert np.array_equal(events[c], want[c]), f"events column {c} differs"
    assert attrs == json.loads(EXPECTED_ATTRS.read_text())


def test_slice_is_a_real_multi_frame_run():
    want = np.load(EXPECTED_EVENTS)
    spec = json.loads((SLICE / "deck_columns.json").read_text())["energy"]
    assert spec["mode"] == "default" and spec["pair_layout"] == "shear" and set(spec["files"]) == \
        {"contacts_pair", "contacts_wall", "atoms"}
    assert (spec["last_step"] - spec["first_step"]) // spec["every"] >= 300
    kinds = set(np.unique(want["partner_kind"]).tolist())
    assert kinds == {0, 1, 2}                          # rock, ball and wall partners
    assert want["open_at_end"].any() and not want["open_at_end"].all()


def test_extract_run_bit_identical(tmp_path):
    run_dir = materialize(tmp_path / "run")
    res = extract_run(run_dir)
    assert res.complete
    assert_matches_expected(run_dir)


def test_extractor_process_bit_identical(tmp_path):
    """`python -m pygrind.energy.extract RUN_DIR`, as the runner launches it."""
    run_dir = materialize(tmp_path / "run")
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "pygrind.energy.extract", str(run_dir)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "complete=True" in p.stdout
    assert_matches_expected(run_dir)


def test_without_accelerations_every_batch_takes_the_binary_estimate(tmp_path, monkeypatch):
    """A spec without gravity (dumps before the wall compute covered every particle) has no particle
    accelerations: the in-step normal speed is the binary-contact estimate in every batch, also in
    those where secondary wall rows were folded (the fold once left an array in the accelerations'
    name, and such batches took the in-step formula with zero accelerations)."""
    from pygrind.config import load_config
    from pygrind.energy.extract import Particles, extract_streams
    from pygrind.energy.extract import episodes

    def no_in_step(*a, **k):
        raise AssertionError("in_step_speed called without accelerations")

    monkeypatch.setattr(episodes, "in_step_speed", no_in_step)
    run_dir = materialize(tmp_path / "run")
    spec = json.loads((run_dir / "deck_columns.json").read_text())["energy"]
    spec.pop("gravity_m_s2")
    spec["pair_layout"] = "full"         # wall dump only: no pair rows to rebuild
    cfg = load_config(run_dir / "config.toml")
    parts = Particles.from_dump(run_dir / "post" / "initial.dump")
    res = extract_streams({"contacts_wall": run_dir / spec["files"]["contacts_wall"]}, spec, cfg, parts, None)
    assert res.stats["secondary_wall_rows"] > 0 and len(res.events["particle_id"]) > 0


if __name__ == "__main__":
    pytest.main([__file__])
