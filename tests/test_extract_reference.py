"""The extractor over a committed slice of real LIGGGHTS dumps gives the events it gave when the
slice was made.

tests/fixtures/extract_slice/ holds a short default-mode run (1 rank, 304 frames of the short pair
dump, the wall dump and the binary atoms dump, with its initial.dump, config.toml and
deck_columns.json; made by make_slice.py there) and the events energy.h5 held when it was made.
tests/fixtures/extract_slice_facets/ is the same slice as pygrind made it before the shell cylinder
and the engine frame (commit 581872a: the still faceted shell, mill.shell_wall = 'facets', decks in
the world frame): a run folder of an earlier version, which the extractor keeps reading alike. It
cannot be made again and is not regenerated.

What is exact and what has a tolerance:
  * exact on every machine: the event count and order, every integer and boolean column, the
    columns taken from the dumps unchanged (t_start_s, t_end_s, share, v_impact_m_s, delta_max_m)
    and the dump-determined attributes and statistics;
  * to FLOAT_RTOL (relative) with the floor FLOAT_ATOL_OF_SCALE x the column's largest |value|: the
    energy columns. They are quadratic forms dᵀQd over each sample interval
    (pygrind.energy.reconstruct), and Q comes from a 4x4 inverse and matrix products, which
    OpenBLAS computes with kernels it picks by CPU at run time; the forms cancel, so the last bits
    of Q move the events' last ~12 bits. Measured on the committed slice: at most 1.02e-12 relative
    (3.2e-14 of the column's largest value) over OPENBLAS_CORETYPE = Prescott, Core2, Atom, Nehalem,
    Sandybridge, Haswell, Zen, SkylakeX, Cooperlake, SapphireRapids, each with and without numpy's
    AVX-512 kernels (NPY_DISABLE_CPU_FEATURES) (docs/validation.md, portable suite). FLOAT_RTOL is
    ten times that, and nine orders of magnitude below the extraction's own accuracy (2 % against
    exact impacts), so what passes is rounding, not a change of the arithmetic.

Strict mode for refactors on the machine that wrote the fixture: PYGRIND_STRICT_SLICE=1 compares
every column bit for bit. A deliberate change of the physics regenerates the expected files
(`PYTHONPATH=. python tests/fixtures/extract_slice/make_slice.py`, which reruns LIGGGHTS;
`write_expected()` below only reruns the extractor over the committed dumps) and says why in its
commit.
"""
from __future__ import annotations

import dataclasses
import json
import lzma
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from pygrind.config import load_config
from pygrind.energy.extract import Particles, driver, episodes, extract_run, extract_streams
from pygrind.energy.store import load_energy
from pygrind.quantities import mill_quantities
from pygrind.runfolder import load_population

SLICE = Path(__file__).parent / "fixtures" / "extract_slice"
FACETS = Path(__file__).parent / "fixtures" / "extract_slice_facets"
EXPECTED_EVENTS = SLICE / "expected_events.npz"
EXPECTED_ATTRS = SLICE / "expected_attrs.json"
SLICES = pytest.mark.parametrize("slice_dir", [SLICE, FACETS], ids=["cylinder", "facets"])
#: relative tolerance of the energy columns: 10x the largest CPU-kernel spread measured (module docstring)
FLOAT_RTOL = 1e-11
#: absolute floor, as a fraction of the column's largest |value|, for events near 0 J (at most 3.2e-14
#: measured; the floor is never what passes an event of the committed slice, whose smallest relative
#: spread is covered by FLOAT_RTOL alone)
FLOAT_ATOL_OF_SCALE = 1e-14
#: PYGRIND_STRICT_SLICE=1: every column bit for bit (the machine that wrote the fixture, refactors)
STRICT = os.environ.get("PYGRIND_STRICT_SLICE", "") == "1"
#: columns copied from the dumps or counted: exact on every machine
EXACT_FLOAT_COLUMNS = ("t_start_s", "t_end_s", "share", "v_impact_m_s", "delta_max_m")
#: energy.h5 attributes and extractor statistics that depend on the dumps only (not on timing)
ATTR_KEYS = ("complete", "n_events", "n_frames", "truncated_frames", "unanchored_slip_contacts",
             "t_stabilization_s", "t_record_end_s", "dt_s", "sample_every_steps", "mode")
STAT_KEYS = ("rows", "unanchored_slip_contacts", "normal_fit_fallbacks", "vt_check_rows",
             "vt_check_agree_fraction", "vt_check_agree_by_role", "pair_frames_without_atoms",
             "secondary_wall_rows", "late_events_merged", "open_contacts_max", "errors", "messages")


def materialize(dst: Path, slice_dir: Path = SLICE) -> Path:
    """The slice as a run folder at dst: the dumps decompressed under the spec's names (regular
    files where the runner would make FIFOs; the extractor reads either)."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("deck_columns.json", "config.toml"):
        shutil.copy(slice_dir / name, dst / name)
    for src in (slice_dir / "post").glob("*.xz"):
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
    run_dir = materialize(Path(work or tempfile.mkdtemp(prefix="extract_slice_")) / "run")
    extract_run(run_dir)
    events, attrs = summary(run_dir)
    np.savez_compressed(EXPECTED_EVENTS, **events)
    EXPECTED_ATTRS.write_text(json.dumps(attrs, indent=1, sort_keys=True) + "\n")


def assert_events_match(events: dict, want) -> None:
    """events (column -> array) against the expectation `want` (column -> array), as the module
    docstring says: exact where the machine cannot matter, energies to FLOAT_RTOL / FLOAT_ATOL_OF_SCALE."""
    assert list(events) == list(want)
    for c in want:
        got, exp = events[c], want[c]
        assert got.dtype == exp.dtype and got.shape == exp.shape, c
        if STRICT or exp.dtype.kind != "f" or c in EXACT_FLOAT_COLUMNS:
            assert np.array_equal(got, exp), f"events column {c} differs"
        else:
            atol = FLOAT_ATOL_OF_SCALE * float(np.abs(exp).max(initial=0.0))
            bad = ~np.isclose(got, exp, rtol=FLOAT_RTOL, atol=atol)
            assert not bad.any(), (f"events column {c} differs beyond rtol {FLOAT_RTOL:g} / atol {atol:.3g} in "
                                   f"{int(bad.sum())} of {len(exp)} events (first at {int(np.argmax(bad))})")


def assert_matches_expected(run_dir: Path, slice_dir: Path = SLICE) -> None:
    events, attrs = summary(run_dir)
    with np.load(slice_dir / EXPECTED_EVENTS.name) as f:
        want = {c: f[c] for c in f.files}
    assert_events_match(events, want)
    assert attrs == json.loads((slice_dir / EXPECTED_ATTRS.name).read_text())


def test_tolerance_catches_a_change_far_below_the_physics():
    """The comparison is not vacuous: the expectation itself passes, and one event's energy moved by
    1e-9 relative (far below any physical significance), or one event's partner id, fails."""
    with np.load(EXPECTED_EVENTS) as f:
        want = {c: f[c] for c in f.files}
    assert_events_match({c: v.copy() for c, v in want.items()}, want)
    for col, change in (("energy_J_per_kg", lambda v: v.__setitem__(7, v[7] * (1 + 1e-9))),
                        ("partner_id", lambda v: v.__setitem__(3, v[3] + 1))):
        moved = {c: v.copy() for c, v in want.items()}
        change(moved[col])
        with pytest.raises(AssertionError, match=col):
            assert_events_match(moved, want)


@SLICES
def test_slice_is_a_real_multi_frame_run(slice_dir):
    want = np.load(slice_dir / EXPECTED_EVENTS.name)
    spec = json.loads((slice_dir / "deck_columns.json").read_text())["energy"]
    assert spec["mode"] == "default" and spec["pair_layout"] == "shear" and set(spec["files"]) == \
        {"contacts_pair", "contacts_wall", "atoms"}
    assert (spec["last_step"] - spec["first_step"]) // spec["every"] >= 300
    kinds = set(np.unique(want["partner_kind"]).tolist())
    assert kinds == {0, 1, 2}                          # rock, ball and wall partners
    assert want["open_at_end"].any() and not want["open_at_end"].all()


@SLICES
def test_extract_run_matches_expected(tmp_path, slice_dir):
    run_dir = materialize(tmp_path / "run", slice_dir)
    res = extract_run(run_dir)
    assert res.complete
    assert_matches_expected(run_dir, slice_dir)


@SLICES
def test_extractor_process_matches_expected(tmp_path, slice_dir):
    """`python -m pygrind.energy.extract RUN_DIR`, as the runner launches it."""
    run_dir = materialize(tmp_path / "run", slice_dir)
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "pygrind.energy.extract", str(run_dir)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "complete=True" in p.stdout
    assert_matches_expected(run_dir, slice_dir)


@SLICES
def test_one_tracker_per_dump_equals_a_rock_and_a_ball_tracker(tmp_path, monkeypatch, slice_dir):
    """The extraction runs one tracker per dump (select "both"); a rock and a ball tracker per dump,
    as before, give the same events and energy books bit for bit and the same statistics."""

    run_dir = materialize(tmp_path / "run", slice_dir)
    spec, cfg, paths = driver._read_run_spec(run_dir)
    derived = mill_quantities(cfg, population=load_population(run_dir))

    def extract():
        parts = Particles.from_dump(run_dir / "post" / "initial.dump")   # (its radii are set in place)
        return driver.extract_streams(paths, spec, cfg, parts, None, derived)

    one = extract()
    tracker = driver.ContactTracker

    class RockAndBall:
        """A rock and a ball tracker fed alike, standing in for the one tracker."""
        def __init__(self, *args, select, **kwargs):
            assert select == "both"
            self.rock = tracker(*args, select="rock", **kwargs)
            self.ball = tracker(*args, select="ball", **kwargs)

        def feed(self, *args):
            events = self.rock.feed(*args)
            self.ball.feed(*args)
            return events

        def close(self):
            events = self.rock.close()
            self.ball.close()
            return events

        def min_open_start(self):
            return self.rock.min_open_start()

        @property
        def check_vt(self):
            return self.rock.check_vt

        @check_vt.setter
        def check_vt(self, value):
            self.rock.check_vt = self.ball.check_vt = value

        def __getattr__(self, name):
            return getattr(self.rock, name)

    monkeypatch.setattr(driver, "ContactTracker", RockAndBall)
    two = extract()
    assert list(one.events) == list(two.events) and len(one.events["particle_id"]) > 100
    for c in one.events:
        assert one.events[c].tobytes() == two.events[c].tobytes(), c
    for f in dataclasses.fields(one.balance):
        a, b = getattr(one.balance, f.name), getattr(two.balance, f.name)
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), f.name
    timing = {"cpu_parse_s", "cpu_track_s", "cpu_total_s", "rss_trace_mb", "peak_rss_mb"}
    assert {k: v for k, v in one.stats.items() if k not in timing} == \
        {k: v for k, v in two.stats.items() if k not in timing}
    assert one.stats["unanchored_slip_contacts"] >= 0 and one.stats["vt_check_rows"] > 0


def test_without_accelerations_every_batch_takes_the_binary_estimate(tmp_path, monkeypatch):
    """A spec without gravity (dumps before the wall compute covered every particle) has no particle
    accelerations: the in-step normal speed is the binary-contact estimate in every batch, also in
    those where secondary wall rows were folded (the fold once left an array in the accelerations'
    name, and such batches took the in-step formula with zero accelerations)."""
    def no_in_step(*a, **k):
        raise AssertionError("in_step_speed called without accelerations")

    monkeypatch.setattr(episodes, "in_step_speed", no_in_step)
    run_dir = materialize(tmp_path / "run", FACETS)     # the faceted shell: secondary wall rows
    spec = json.loads((run_dir / "deck_columns.json").read_text())["energy"]
    spec.pop("gravity_m_s2")
    spec["pair_layout"] = "full"         # wall dump only: no pair rows to rebuild
    cfg = load_config(run_dir / "config.toml")
    parts = Particles.from_dump(run_dir / "post" / "initial.dump")
    res = extract_streams({"contacts_wall": run_dir / spec["files"]["contacts_wall"]}, spec, cfg, parts, None,
                          mill_quantities(cfg))
    assert res.stats["secondary_wall_rows"] > 0 and len(res.events["particle_id"]) > 0


if __name__ == "__main__":
    pytest.main([__file__])
