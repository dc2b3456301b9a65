"""The library interface of pygrind, each entry point returning a result object::

    import pygrind
    cfg = pygrind.MillConfig().replace(name="demo", sim={"record_time_s": 2.0})
    run = pygrind.run(cfg, "runs/demo")                   # -> RunFolder (LIGGGHTS)
    S = pygrind.rate(run, pygrind.Material(gamma_D=2.0))  # -> RateResult
    print(S.table)                                        # one row per size class, 1/min
    S.save(); S.plot("figures/")                          # rate.json, first_order.png, survival.png
    k = pygrind.solve_kinetics("examples/kinetics_feed.toml")      # -> KineticsResult
    lib = pygrind.solve_liberation("examples/liberate_concentrate.toml", target=0.8)

    sw = pygrind.run_sweep("scripts/sweeps/phi.toml", "sweeps/phi")   # -> SweepResult
    up = pygrind.scale_up("sweeps/phi")                   # -> ScaleupResult (relative S vs Austin)

The grinding cycles, the numpy DEM, the energy report and the cross-check are here too
(``pygrind.api.grind``, ``refdem``, ``energy``, ``crosscheck``: at the top level these names are
pygrind's subpackages).  Every command of the CLI (pygrind.cli) is a thin layer over these calls.
"""
from __future__ import annotations

import time
from functools import cached_property
from pathlib import Path

import pandas as pd

from .breakage.histories import Histories, histories_from_energy, load_run_energy
from .breakage.replay import RunReplay, replay_run
from .breakage.report import RateResult, analyse_rate
from .config import MillConfig, load_config
from .energy.analysis import record_run_energy
from .energy.report import EnergyReport, energy_report
from .energy.store import EnergyData
from .engine.plots import run_panels
from .engine.profile import LiggghtsProfile
from .engine.readers import last_snapshot
from .engine.runner import PreparedRun, default_run_dir, run_condition
from .errors import UserError, ValidationError
from .figures import render
from .fileio import read_json_object, regular_file
from .geometry import DrumGeometry
from .grind.cycle import GrindResult, GrindSettings, open_grind as open_grind_folder, run_grind
from .refdem.crosscheck import CrosscheckResult, crosscheck_config, recompute, run_crosscheck
from .refdem.engine import Particles
from .refdem.run import particles_from_dump, run_refdem
from .runfolder import RUN_FILES, RunSummary, run_status, safe_subdir
from .scaleup.analysis import ScaleupResult, scaleup as scale_up
from .scaleup.scheduler import run_sweep
from .scaleup.status import SweepResult
from .validation import INT_LIMIT, check, check_type, integer, optional, shown

__all__ = ["run", "refdem", "energy", "rate", "replay", "grind", "open_grind", "crosscheck", "crosscheck_from",
           "run_sweep", "scale_up", "RunFolder", "RateResult", "EnergyReport", "RunReplay", "GrindResult",
           "CrosscheckResult", "SweepResult", "ScaleupResult"]


#: largest series.csv read (a row per thermo output: a few MB for the longest runs)
MAX_SERIES_BYTES = 1 << 30


class RunFolder:
    """A DEM run folder (``pygrind run``, ``pygrind.run``, ``pygrind refdem``) opened for analysis:
    what the run wrote, each file read when first asked for: the condition (config.toml), its
    record (summary.json, a :class:`pygrind.runfolder.RunSummary`), the thermo series (series.csv),
    the collision energies (energy.h5) and the per-rock collision histories drawn from them.
    Nothing in the folder is modified. ``RunFolder(path)`` raises a UserError if ``path`` is not a
    run folder (none of config.toml, summary.json, energy.h5 in it)."""

    def __init__(self, path):
        p = Path(check_type("RunFolder path", path, (str, Path), "the path of a run folder"))
        if not p.is_dir():
            raise UserError(f"run folder {p} does not exist" if not p.exists() else f"{p} is a file, not a run folder")
        if not any((p / f).exists() for f in RUN_FILES):
            raise UserError(f"{p} is not a run folder: none of {', '.join(RUN_FILES)} in it "
                            f"(make one with pygrind.run or `pygrind run`)")
        self.path = p

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def __fspath__(self) -> str:
        return str(self.path)

    def _need(self, name: str) -> Path:
        f = self.path / name
        if not f.exists():
            raise UserError(f"{f} does not exist: the run did not write it (status: {self.status})")
        return f

    @cached_property
    def config(self) -> MillConfig:
        """The run's condition from config.toml."""
        return load_config(self._need("config.toml"))

    @cached_property
    def geometry(self) -> DrumGeometry:
        """The drum geometry of the run's condition (for its figures)."""
        return DrumGeometry.from_config(self.config)

    @classmethod
    def of_run(cls, run: PreparedRun) -> "RunFolder":
        """The view of a run's own folder, holding the geometry the run derived (not derived again)."""
        view = cls(run.run_dir)
        view.__dict__["geometry"] = run.derived.geometry
        return view

    @cached_property
    def summary(self) -> RunSummary:
        """summary.json: status, counts, durations, power draw, energy events, files."""
        self._need("summary.json")
        return RunSummary.read(self.path)

    @cached_property
    def series(self) -> pd.DataFrame:
        """The thermo series (series.csv): time, stage, speeds, torque, power, kinetic energy."""
        return pd.read_csv(regular_file(self._need("series.csv"), "thermo series", MAX_SERIES_BYTES))

    @property
    def status(self) -> str:
        """'complete', or why not: 'no-summary', 'interrupted', 'failed', 'energy-incomplete', ...
        (:func:`pygrind.runfolder.run_status`)."""
        return run_status(self.path)

    @property
    def complete(self) -> bool:
        """The run finished, and so did its energy.h5 if the condition records energies."""
        return self.status == "complete"

    def energy(self):
        """The collision-energy data (EnergyData: particles, events, attrs) of energy.h5."""
        return load_run_energy(self.path)

    def histories(self, basis: str = "total", wall_share: float | None = None):
        """Per-rock collision histories (breakage.Histories) of the recorded window; basis 'total' or
        'normal' energy, wall_share the rock's share of rock-wall contacts (None: as extracted)."""
        return histories_from_energy(self.energy(), basis, wall_share)

    def rate(self, material=None, **kw) -> RateResult:
        """``pygrind.rate`` of this run (see :func:`pygrind.breakage.report.analyse_rate`)."""
        return analyse_rate(self, material, **kw)

    def snapshot(self) -> pd.DataFrame | None:
        """The last complete particle snapshot (post/particles.dump; world frame), with attrs t_s and
        drum_angle_rad; None if there is none."""
        f = self.path / "post" / "particles.dump"
        fr = last_snapshot(f) if f.is_file() else None
        if fr is None:
            return None
        step, snap = fr
        s = self.summary
        t_settle = float(s.durations_s.get("settle", 0.0))
        snap.attrs["t_s"] = step * s.dt_s
        snap.attrs["drum_angle_rad"] = (step * s.dt_s - t_settle) * s.omega_rad_s
        return snap

    def plot(self, target=None, record: bool = False):
        """The run's figures (mean speeds, power draw, the charge in the last snapshot;
        pygrind.engine.plots) into a folder, into Axes, or as new Figures (:func:`pygrind.figures.render`).
        record: also list the written files in summary.json "figures" (what ``pygrind run`` does)."""
        series = self.series if (self.path / "series.csv").is_file() else pd.DataFrame()
        snap = self.snapshot()
        t_stab = float(self.summary.durations_s.get("energies_counted_from", 0.0))
        panels = run_panels(series, snap, self.geometry, t_stab,
                            snap.attrs["t_s"] if snap is not None else float("nan"),
                            snap.attrs["drum_angle_rad"] if snap is not None else 0.0)
        out = render(target, panels)
        if record and isinstance(target, (str, Path)):
            s = RunSummary.read(self.path)
            s.extra["figures"] = [str(Path(p).relative_to(self.path)) for p in out]
            s.write(self.path)
            self.__dict__.pop("summary", None)
        return out



def _condition(condition) -> MillConfig:
    """A MillConfig from a MillConfig or the path of a condition TOML."""
    if isinstance(condition, (str, Path)):
        return load_config(condition)
    if isinstance(condition, MillConfig):
        return condition
    raise UserError(f"condition: a MillConfig or the path of a condition TOML, not {type(condition).__name__}")


def _folder(where: str, value) -> Path | None:
    """None, or value (a str or Path, not empty) as a Path; a ValidationError otherwise."""
    if value is None:
        return None
    check_type(where, value, (str, Path), "the path of a folder")
    if str(value) == "":
        raise ValidationError(f"{where} is empty; give a folder")
    return Path(value)


def _profile(profile) -> LiggghtsProfile | None:
    """None or a LiggghtsProfile (pygrind.engine.profile.resolve_profile makes one)."""
    return None if profile is None else check_type("profile", profile, LiggghtsProfile,
                                                   "a LiggghtsProfile (pygrind.engine.profile.resolve_profile)")


def _flags(**flags) -> None:
    """ValidationError naming the first keyword that is not a bool."""
    for name, v in flags.items():
        check_type(name, v, bool, "True or False")


def _source(where: str, source) -> Path:
    """The path of a RunFolder or a path (str or Path) of a run folder or of its energy.h5."""
    if isinstance(source, RunFolder):
        return source.path
    return _folder(where, check_type(where, source, (str, Path), "a RunFolder or the path of a run folder"))


def run(condition, out=None, profile=None, overwrite: bool = False, force: bool = False) -> RunFolder:
    """Run the DEM (LIGGGHTS) on one condition, record its energies and draw its figures; open the
    run folder it wrote.

    condition: a MillConfig or the path of a condition TOML; out: the run folder (default
    runs/NAME-TIMESTAMP), refused if it holds anything unless overwrite (pygrind's own outputs in
    it are removed first, :func:`pygrind.runfolder.claim_run_dir`); profile: how the engine is
    launched (ranks per stage); force: start a condition beyond the size limits
    (:func:`pygrind.engine.runner.check_size`).  A failed or interrupted run keeps its folder,
    with its energy record and figures of what it wrote (:func:`analyse_record`); the error
    propagates."""
    cfg = _condition(condition)
    _flags(overwrite=overwrite, force=force)
    run_dir = _folder("out", out) or default_run_dir(cfg)
    profile = _profile(profile)
    run_condition(cfg, run_dir, profile=profile, overwrite=overwrite, force=force, on_recorded=analyse_record)
    return RunFolder(run_dir)


def analyse_record(run: PreparedRun) -> None:
    """What pygrind adds to a recorded LIGGGHTS run: the energy record and books in summary.json
    (:func:`pygrind.energy.analysis.record_run_energy`) and the run's figures in figures/ (listed in
    summary.json "figures")."""
    record_run_energy(run.run_dir)
    RunFolder.of_run(run).plot(safe_subdir(run.run_dir, "figures"), record=True)


def refdem(condition, out=None, max_steps: int | None = None, progress: bool | None = None,
           settled=None) -> RunFolder:
    """Run the reduced numpy DEM on one condition (:func:`pygrind.refdem.run.run_refdem`) and open the
    run folder it wrote (default runs/NAME-refdem-TIMESTAMP). max_steps (>= 1) stops early;
    settled: start the rotation from a settled bed, the last frame of a LIGGGHTS dump (a path, e.g.
    a run's post/initial.dump) or reference-DEM Particles, instead of inserting and settling."""
    cfg = _condition(condition)
    optional("max_steps", max_steps, integer(1, INT_LIMIT, hi_open=True))
    if progress is not None:
        _flags(progress=progress)
    if isinstance(settled, (str, Path)):
        settled = particles_from_dump(settled)          # run_refdem checks its atom types
    elif settled is not None:
        check_type("settled", settled, Particles, "the path of a dump or reference-DEM Particles")
    run_dir = _folder("out", out) or Path("runs") / f"{cfg.name}-refdem-{time.strftime('%Y%m%d-%H%M%S')}"
    run_refdem(cfg, run_dir, max_steps=max_steps, progress=progress, settled=settled)
    return RunFolder(run_dir)


def energy(source, size_class: int = 0) -> EnergyReport:
    """The collision-energy report of a run folder (RunFolder or path) or of its energy.h5: summary
    per partner kind, energy books, figures (:func:`pygrind.energy.report.energy_report`)."""
    check("size_class", size_class, integer(0, 1 << 16))
    return energy_report(_source("source", source), size_class)


def replay(run, material, seed: int, size_class: int = 0, n_times: int = 201, **kw) -> RunReplay:
    """Seeded stochastic breakage of one size class of a run's recorded histories
    (:func:`pygrind.breakage.replay.replay_run`; keywords energy_basis, wall_share, size_basis)."""
    _keywords("replay", kw, RATE_KEYWORDS)
    return replay_run(_source("run", run), material, seed, size_class, n_times, **kw)


def grind(condition, out=None, settings=None, stop_after: int | None = None, profile=None,
          log=None) -> GrindResult:
    """Grinding in the DEM (:func:`pygrind.grind.cycle.run_grind`): run or resume the breakage cycles
    of a condition into out (default runs/grind-NAME) until the top size holds settings.until of its
    mass (stop_after: end after that many cycles; the same call resumes). log(message) gets the
    progress lines."""
    cfg = _condition(condition)
    folder = _folder("out", out) or Path("runs") / f"grind-{cfg.name}"
    if settings is not None:
        check_type("settings", settings, GrindSettings, "a GrindSettings")
    optional("stop_after", stop_after, integer(1, INT_LIMIT, hi_open=True))
    profile = _profile(profile)
    state = run_grind(cfg, folder, settings, log=log, stop_after_cycles=stop_after, profile=profile)
    return GrindResult(folder, state, read_json_object(folder / "summary.json", "grind summary"))


def open_grind(folder) -> GrindResult:
    """An existing grind folder's result, its summary.json and figures rewritten from its state."""
    return open_grind_folder(_folder("folder", folder))


def crosscheck(condition=None, overrides=None, out="runs/crosscheck", quick: bool = False, sequential: bool = False,
               profile=None, progress: bool | None = None) -> CrosscheckResult:
    """LIGGGHTS against the reduced numpy DEM on the cross-check's condition (a condition TOML or
    None for its default, then overrides "section.key=value"; quick: the short smoke-test record):
    both runs into out/liggghts and out/numpy, the ratios with 95 % intervals and verdicts
    (:func:`pygrind.refdem.crosscheck.run_crosscheck`; sequential: the numpy DEM after LIGGGHTS
    instead of beside it)."""
    if condition is not None:
        check_type("condition", condition, (str, Path, MillConfig), "a MillConfig or the path of a condition TOML")
    if overrides is not None:
        for o in check_type("overrides", overrides, (list, tuple), "a list of 'section.key=value'"):
            check_type("overrides", o, str, "'section.key=value' strings")
    _flags(quick=quick, sequential=sequential)
    out, profile = _folder("out", out), _profile(profile)
    cfg = crosscheck_config(condition, overrides, quick=quick)
    return run_crosscheck(cfg, out, progress=progress, profile=profile, concurrent=False if sequential else None)


def crosscheck_from(folder) -> CrosscheckResult:
    """The cross-check table recomputed from a saved folder's crosscheck.json (no engine runs)."""
    return recompute(_folder("folder", folder))


def rate(source, material=None, classes=None, block_s=None, **kw) -> RateResult:
    """Specific rate of breakage S per size class of a run (RunFolder, run folder path, energy.h5
    path, EnergyData) or of collision Histories; see :func:`pygrind.breakage.report.analyse_rate`
    (keywords size_basis, energy_basis, wall_share)."""
    if not isinstance(source, (EnergyData, Histories)):
        _source("source", source)
    _keywords("rate", kw, RATE_KEYWORDS)
    return analyse_rate(source, material, classes, block_s, **kw)


#: the keywords rate() and replay() pass on (pygrind.breakage.report.analyse_rate, replay_run)
RATE_KEYWORDS = ("size_basis", "energy_basis", "wall_share")


def _keywords(where: str, kw: dict, allowed: tuple[str, ...]) -> None:
    """ValidationError naming the first keyword not in allowed."""
    for k in kw:
        if k not in allowed:
            raise ValidationError(f"{where}: unknown keyword {shown(k)}; allowed: {', '.join(allowed)}")
