"""Engine runner: prepare a run folder, execute LIGGGHTS stage by stage, record the results.

Three separate pieces, as in ASE's GenericFileIO calculators:
  * writing the input    -> `prepare_run` (config.toml, meshes, decks via `deck.build_deck`): a
                            :class:`PreparedRun` that carries the condition, its derived quantities
                            (built once, with the drum geometry), the decks and the profile
  * executing the engine -> `execute_stage` (`pygrind.engine.launch`: the LIGGGHTS profile's
                            launcher + executable, progress, errors; machine settings never come
                            from a condition file)
  * reading the results  -> `pygrind.engine.results.collect` (pure parsers of the run folder's
                            files), then `results.record` writes series.csv, VTK and summary.json

`run_condition` does all three. The energy books and the figures are computed from the finished
folder by the caller (:func:`pygrind.api.run`). A failed or interrupted run keeps its folder:
config, decks, meshes, logs and every result written.
"""
from __future__ import annotations

import os
import platform
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from ..config import MillConfig, dump_toml
from ..errors import ConfigError, EngineError, UserError
from ..fileio import atomic_write_json, atomic_write_text, safe_open_for_write
from ..provenance import code_version
from ..quantities import MillQuantities, mill_quantities
from ..runfolder import POPULATION_FILE, RunSummary, claim_run_dir, release_run_dir
from ..signals import child_setup, install_sigterm_as_interrupt, interrupts_deferred, python_child_env
from .deck import Deck, build_deck, stage_ranks
from .dumps import contact_dump_lines
from .launch import start_engine, stop_engine
from .logparse import find_error, inserted_per_fix, is_thermo_header
from .mesh import drum_mesh, engine_meshes, estimate_triangles, write_engine_stl, write_stl
from .profile import LiggghtsProfile, resolve_profile
from .results import collect, record


@dataclass(frozen=True)
class PreparedRun:
    """One run written and ready to execute: its folder, the condition, its derived quantities (with
    the drum geometry; derived once), the decks, the profile they are written for, and an explicit
    population (list of (diameter_m, count, is_ball) per atom type) or None."""
    run_dir: Path
    cfg: MillConfig
    derived: MillQuantities
    deck: Deck
    profile: LiggghtsProfile
    population: list | None = None


def default_run_dir(cfg: MillConfig, root: str | Path = "runs") -> Path:
    return Path(root) / f"{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"


#: largest particle count and mesh triangle count `pygrind run` starts without --force: beyond
#: them LIGGGHTS (and building the meshes) takes hours to days on a workstation (docs/validation.md)
MAX_PARTICLES = 500_000
MAX_TRIANGLES = 200_000


def check_size(cfg: MillConfig, derived: MillQuantities, force: bool = False) -> dict:
    """The particle and mesh triangle counts of a condition (estimated before anything is built);
    a ConfigError naming the count and the limit if one exceeds MAX_PARTICLES or MAX_TRIANGLES,
    unless force."""
    d = derived
    n = {"particles": int(d.n_balls + d.n_rocks), "triangles": estimate_triangles(cfg, d.geometry)}
    if not force:
        for what, limit, hint in (("particles", MAX_PARTICLES, "balls + rocks"),
                                  ("triangles", MAX_TRIANGLES, "mesh triangles; raise mill.mesh_*_edge_mm")):
            if n[what] > limit:
                raise ConfigError(f"this condition needs about {n[what]:.3g} {what} ({hint}, {d.n_balls} balls, "
                                  f"{d.n_rocks} rocks); allowed at most {limit:,} without --force")
    return n


def prepare_run(cfg: MillConfig, run_dir: str | Path, derived: MillQuantities, profile: LiggghtsProfile,
                population=None, energy_lines=None) -> PreparedRun:
    """Write config.toml, the meshes and both decks into run_dir (created); return the PreparedRun.

    derived: mill_quantities(cfg, population), the quantities the meshes, the decks and the results all use;
    profile: the ranks per stage the decks' processor grids are written for (deck.stage_ranks);
    population (optional): list of (diameter_m, count, is_ball) per atom type overriding the feed
    split (pygrind.quantities.mill_quantities), written to run_dir/population.json as well; energy_lines: the
    contact-dump lines function of the deck (pygrind.engine.dumps.contact_dump_lines), needed
    unless energy.mode = 'off'."""
    cfg.validate()
    if cfg.energy.mode != "off" and energy_lines is None:
        raise UserError("energy.mode = '{cfg.energy.mode}' needs the contact-dump lines (energy_lines)")
    run_dir = Path(run_dir)
    for sub in ("meshes", "post", "figures"):
        (run_dir / sub).mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.toml", dump_toml(cfg))
    g = derived.geometry
    write_stl(drum_mesh(cfg, g), run_dir / "meshes" / "drum.stl")          # world frame, for viewing
    engine = engine_meshes(cfg, g)                                         # LIGGGHTS' frame
    for name, mesh in engine.items():
        write_engine_stl(mesh, run_dir / "meshes" / f"{name}.stl")
    if population is not None:
        atomic_write_json(run_dir / POPULATION_FILE,
                          {"types": [{"type": k + 1, "diameter_m": float(dm), "count": int(n), "is_ball": bool(b)}
                                     for k, (dm, n, b) in enumerate(population)]}, indent=1)
    deck = build_deck(cfg, derived, energy_lines=energy_lines if cfg.energy.mode != "off" else None,
                      has_lifters="lifters" in engine, ranks=stage_ranks(cfg, profile))
    deck.write(run_dir)
    return PreparedRun(run_dir, cfg, derived, deck, profile, population)


class _Progress:
    """tqdm bar over simulated time (s), fed with thermo step numbers."""

    def __init__(self, enabled: bool, total_s: float, dt: float, desc: str):
        self.dt, self.bar, self.last = dt, None, 0.0
        if enabled:
            self.bar = tqdm(total=round(total_s, 4), desc=desc, unit="sim-s", file=sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3f}/{total:.3f} sim-s "
                                       "[{elapsed}<{remaining}]")

    def step(self, step: int, step0: int):
        if self.bar is None:
            return
        t = round((step - step0) * self.dt, 4)
        if t > self.last:
            self.bar.update(min(t, self.bar.total) - self.last)
            self.last = min(t, self.bar.total)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _watch(companion: subprocess.Popen, engine: subprocess.Popen, died: threading.Event,
           poll_s: float = 0.5) -> None:
    """Stop the engine if its companion (the energy extractor reading its FIFOs) exits first:
    LIGGGHTS would otherwise block forever writing to a FIFO nobody reads."""
    while engine.poll() is None:
        if companion.poll() is not None:
            died.set()
            stop_engine(engine)
            return
        time.sleep(poll_s)


def execute_stage(profile: LiggghtsProfile, run_dir: Path, deck_name: str, log_name: str, n_steps: int,
                  step0: int, dt: float, desc: str, companion: subprocess.Popen | None = None,
                  n_ranks: int | None = None) -> float:
    """Run one deck with the profile's launcher and executable on n_ranks (default profile.n_ranks);
    stream its screen output to `<log>.screen`; return wall time (s).

    Raises EngineError quoting LIGGGHTS' ERROR line and the log path if the engine fails, or if the
    `companion` process (the energy extractor) exits while the engine still runs.
    """
    screen_path = run_dir / (log_name + ".screen")
    prog = _Progress(profile.progress, n_steps * dt, dt, desc)
    t0 = time.perf_counter()
    in_thermo = False
    with safe_open_for_write(screen_path) as screen:
        proc = start_engine(profile, run_dir, deck_name, log_name, n_ranks)
        died = threading.Event()
        if companion is not None:
            threading.Thread(target=_watch, args=(companion, proc, died), daemon=True).start()
        try:
            for line in proc.stdout:
                screen.write(line)
                if is_thermo_header(line) if line.strip() else False:
                    in_thermo = True
                    continue
                if in_thermo:
                    tok = line.split(None, 1)
                    if tok and tok[0].isdigit():
                        prog.step(int(tok[0]), step0)
                    else:
                        in_thermo = False
            rc = proc.wait()
        except BaseException:
            stop_engine(proc)
            raise
        finally:
            prog.close()
    wall = time.perf_counter() - t0
    if died.is_set():
        raise EngineError(f"the energy extractor exited (code {companion.returncode}) while LIGGGHTS ran "
                          f"{deck_name}; LIGGGHTS was stopped. See {run_dir / 'extract.log'}")
    if rc != 0:
        text = screen_path.read_text(errors="replace")
        log = run_dir / log_name
        err = find_error(text) or (find_error(log.read_text(errors="replace")) if log.exists() else None)
        raise EngineError(f"LIGGGHTS failed in {deck_name} (exit code {rc}): "
                          f"{err or 'no ERROR line; see the log'}\n  log: {log}\n  screen: {screen_path}")
    return wall


def _start_extractor(run_dir: Path, deck: Deck) -> subprocess.Popen | None:
    if not deck.energy:
        return None
    for rel in deck.energy.get("fifos", []):
        p = run_dir / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.exists():
            p.unlink()
        os.mkfifo(p)
    log = safe_open_for_write(run_dir / "extract.log")
    # absolute: the extractor runs with cwd = run_dir, so a relative run_dir would not resolve
    return subprocess.Popen([sys.executable, "-m", "pygrind.energy.extract", str(Path(run_dir).resolve())], cwd=run_dir,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=python_child_env(),
                            preexec_fn=child_setup(signal.SIGINT))


def _finish_extractor(proc: subprocess.Popen | None, run_dir: Path, deck: Deck, timeout_s: float = 600) -> int | None:
    """Wait for the extractor. If LIGGGHTS never opened a FIFO, open it ourselves so the reader sees EOF."""
    if proc is None:
        return None
    for rel in deck.energy.get("fifos", []):
        try:
            fd = os.open(run_dir / rel, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)
        except OSError:
            pass
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stop_engine(proc)
        return proc.returncode


def check_insertion(log_settle: Path, expected: dict[int, int], diameter_m) -> None:
    """Raise EngineError if insert/pack placed fewer particles of an atom type than asked (LIGGGHTS only
    warns, "Less insertions than requested"): the charge does not fit the insertion region.
    expected: {atom type: count its `fix ins<type>` must place} (Deck.inserted)."""
    got = inserted_per_fix(Path(log_settle).read_text(errors="replace"))
    short = [(t, got.get(t, 0), n) for t, n in sorted(expected.items()) if n and got.get(t, 0) < n]
    if short:
        t, g, n = short[0]
        raise EngineError(f"settle: LIGGGHTS placed only {g} of {n} particles of atom type {t} "
                          f"({diameter_m[t - 1] * 1e3:.4g} mm; {len(short)} type(s) short) in the drum: the charge "
                          f"does not fit the insertion region. Lower balls.filling_J or rock.filling_U, or raise "
                          f"packing.*_porosity. See {log_settle}")


def run_condition(cfg: MillConfig, out_dir: str | Path | None = None, population=None,
                  profile: LiggghtsProfile | None = None, *, overwrite: bool = False,
                  force: bool = False, on_settled: Callable[[Path], None] | None = None,
                  on_recorded: Callable[[PreparedRun], None] | None = None) -> RunSummary:
    """Prepare, run both stages (with collision-energy extraction unless energy.mode = 'off'), record.

    Returns the run's RunSummary (also in run_dir/summary.json, written even if a stage fails, then
    quoting the error; the folder keeps everything written).
    out_dir: the run folder (default runs/NAME-TIMESTAMP). One that holds anything is refused
    (UserError) unless overwrite, which removes pygrind's own outputs from it first
    (:func:`pygrind.runfolder.claim_run_dir`); run.lock marks the folder while the run goes on.
    force: start even if the condition exceeds MAX_PARTICLES or MAX_TRIANGLES (:func:`check_size`).
    population (optional): explicit (diameter_m, count, is_ball) per atom type, see prepare_run; the
    extractor reads it back from population.json for the contact law.
    profile: how LIGGGHTS is launched (executable, launcher, ranks, progress); None resolves the
    user's (pygrind.engine.profile.resolve_profile: profile file, environment). summary.json's
    "engine" entry records it.
    on_settled: called with the run folder once the settled bed is complete (post/initial.dump
    written and every particle inserted), before the drum turns; it runs while LIGGGHTS waits, so it
    should only start work (the cross-check starts the numpy DEM from that bed here).
    on_recorded: called with the PreparedRun once summary.json is written, also after a failure or
    an interrupt, while the folder is still this run's (its run.lock held): the caller's analysis of
    the record (pygrind.api.run adds the energy books and the figures). An Exception it raises is
    noted in summary.json "collect_problems", never replacing the run's own outcome.
    """
    cfg.validate()
    d = mill_quantities(cfg, population=population)     # derived once: size check, meshes, decks, results
    check_size(cfg, d, force)
    run_dir = Path(out_dir) if out_dir else default_run_dir(cfg)
    profile = profile or resolve_profile()
    claim_run_dir(run_dir, overwrite)
    try:
        run = prepare_run(cfg, run_dir, d, profile, population=population, energy_lines=contact_dump_lines)
    except BaseException as e:
        try:
            with interrupts_deferred():
                _record_unprepared(cfg, run_dir, e)
        finally:
            release_run_dir(run_dir)
        raise
    try:
        return run_stages(run, on_settled, on_recorded)
    finally:
        release_run_dir(run_dir)


def _record_unprepared(cfg: MillConfig, run_dir: Path, e: BaseException) -> None:
    """summary.json of a run stopped while its folder was prepared (mesh, decks), before LIGGGHTS
    started: status 'interrupted' (Ctrl-C, SIGTERM) or 'failed' with the error, so that the folder
    reads as a run that did not finish rather than as an unknown folder."""
    interrupted = isinstance(e, KeyboardInterrupt)
    RunSummary(status="interrupted" if interrupted else "failed", condition=cfg.to_dict(),
               error=None if interrupted else (str(e) or type(e).__name__), host=platform.node(),
               finished_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"), code=code_version(),
               extra={"stopped_in": "prepare"}).write(run_dir)


def run_stages(run: PreparedRun, on_settled: Callable[[Path], None] | None = None,
               on_recorded: Callable[[PreparedRun], None] | None = None) -> RunSummary:
    """Both stages of a prepared run folder, then collect and record (also after a failure or
    interrupt) and call on_recorded (see run_condition); returns the RunSummary of summary.json."""
    cfg, run_dir, deck, d, profile = run.cfg, run.run_dir, run.deck, run.derived, run.profile
    ranks = stage_ranks(cfg, profile)
    walls: dict[str, float] = {}
    status, error = "failed", None
    extractor = None
    restore_sigterm = install_sigterm_as_interrupt()   # SIGTERM handled like Ctrl-C
    try:
        walls["settle"] = execute_stage(profile, run_dir, "settle.in", deck.files["log_settle"], deck.steps["settle"],
                                        0, d.dt, "settle", n_ranks=ranks["settle"])
        check_insertion(run_dir / deck.files["log_settle"], deck.inserted, d.type_diameter())
        if on_settled is not None:
            on_settled(run_dir)
        stab = deck.steps.get("stabilize", 0)          # the stabilisation as a stage of its own
        if stab:
            walls["stabilize"] = execute_stage(profile, run_dir, "stabilize.in", deck.files["log_stabilize"], stab,
                                               deck.steps["settle"], d.dt, "stabilize", n_ranks=ranks["stabilize"])
        extractor = _start_extractor(run_dir, deck)
        walls["rotate"] = execute_stage(profile, run_dir, "rotate.in", deck.files["log_rotate"],
                                        deck.steps["rotate"] - stab, deck.steps["settle"] + stab, d.dt, "rotate",
                                        companion=extractor, n_ranks=ranks["rotate"])
        status = "complete"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except Exception as e:
        error = str(e) or type(e).__name__
        raise
    finally:
        restore_sigterm()
        with interrupts_deferred():        # a second stop cannot cut the record short (SIGKILL can)
            t_ex = time.perf_counter()
            rc = _finish_extractor(extractor, run_dir, deck)
            if extractor is not None:
                walls["extract_after_engine"] = time.perf_counter() - t_ex
            _remove_forced_restarts(run_dir)
            summary = record(run, collect(run), walls, status, extractor_rc=rc, error=error)
            if on_recorded is not None:
                try:
                    on_recorded(run)
                except Exception as e:  # noqa: BLE001  (the caller's analysis never costs the run's outcome)
                    summary = RunSummary.read(run_dir)
                    summary.extra.setdefault("collect_problems", {})["on_recorded"] = f"{type(e).__name__}: {e}"
                    summary.write(run_dir)
    return RunSummary.read(run_dir) if on_recorded is not None else summary


def _remove_forced_restarts(run_dir: Path) -> None:
    """LIGGGHTS writes restart_forced_liggghts_<step>.data when a signal stops it; pygrind never
    resumes a stage from it, so it is removed (post/settled.restart is the restart a run keeps)."""
    for f in Path(run_dir).glob("restart_forced_liggghts_*.data"):
        f.unlink(missing_ok=True)          # a link is removed itself, never followed
