"""Engine runner: prepare a run folder, execute LIGGGHTS stage by stage, collect results.

Three separate pieces, as in ASE's GenericFileIO calculators:
  * writing the input    -> `prepare_run` (config.toml, meshes, decks via `deck.build_deck`)
  * executing the engine -> `execute_stage` (the LIGGGHTS profile's launcher + executable, progress,
                            errors; `pygrind.engine.profile`: machine settings never come from a
                            condition file)
  * reading the results  -> `pygrind.engine.results.collect` (pure parsers, figures, summary.json)

A failed or interrupted run keeps its folder: config, decks, meshes, logs and every result written.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..config import MillConfig, dump_toml
from ..derived import Derived, derive
from ..fileio import atomic_write_json, atomic_write_text, safe_open_for_write
from ..signals import Terminated, child_setup, install_sigterm_as_interrupt  # noqa: F401 (Terminated re-exported)
from ..errors import ConfigError, EngineError, UserError
from ..runfolder import claim_run_dir, release_run_dir
from .deck import Deck, build_deck, stage_ranks
from .logparse import find_error, is_thermo_header
from .mesh import drum_mesh, engine_meshes, estimate_triangles, write_engine_stl, write_stl
from .profile import LiggghtsProfile, resolve_profile

INSTALL_HINT = ("install it with: sudo apt-get update && sudo apt-get install -y --no-install-recommends "
                "liggghts   (Debian package; brings /usr/bin/liggghts and Open MPI's mpirun)")


@dataclass
class RunResult:
    run_dir: Path
    summary: dict = field(default_factory=dict)
    wall_time_s: dict = field(default_factory=dict)


def default_run_dir(cfg: MillConfig, root: str | Path = "runs") -> Path:
    return Path(root) / f"{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"


def _energy_lines_fn(cfg: MillConfig):
    if cfg.energy.mode == "off":
        return None
    try:
        from ..energy.dumps import contact_dump_lines
    except ImportError as e:  # pragma: no cover - only while the energy package is incomplete
        raise UserError(f"energy extraction is not available ({e}); set energy.mode = 'off'") from None
    return contact_dump_lines


POPULATION_FILE = "population.json"

#: largest particle count and mesh triangle count `pygrind run` starts without --force: beyond
#: them LIGGGHTS (and building the meshes) takes hours to days on a workstation (docs/validation.md)
MAX_PARTICLES = 500_000
MAX_TRIANGLES = 200_000


def check_size(cfg: MillConfig, population=None, force: bool = False, derived: Derived | None = None) -> dict:
    """The particle and mesh triangle counts of a condition (estimated before anything is built);
    a ConfigError naming the count and the limit if one exceeds MAX_PARTICLES or MAX_TRIANGLES,
    unless force. derived: derive(cfg, population) if the caller has it."""
    d = derived or derive(cfg, population=population)
    n = {"particles": int(d.n_balls + d.n_rocks), "triangles": estimate_triangles(cfg, d.geometry)}
    if not force:
        for what, limit, hint in (("particles", MAX_PARTICLES, "balls + rocks"),
                                  ("triangles", MAX_TRIANGLES, "mesh triangles; raise mill.mesh_*_edge_mm")):
            if n[what] > limit:
                raise ConfigError(f"this condition needs about {n[what]:.3g} {what} ({hint}, {d.n_balls} balls, "
                                  f"{d.n_rocks} rocks); allowed at most {limit:,} without --force")
    return n


def prepare_run(cfg: MillConfig, run_dir: str | Path, population=None,
                profile: LiggghtsProfile | None = None, derived: Derived | None = None) -> Deck:
    """Write config.toml, the meshes and both decks into run_dir (created); return the Deck.

    population (optional): list of (diameter_m, count, is_ball) per atom type overriding the feed
    split (pygrind.derived.derive); it is written to run_dir/population.json as well.
    profile: the ranks per stage the decks' processor grids are written for (deck.stage_ranks;
    default LiggghtsProfile()). derived: derive(cfg, population) if the caller has it already (the
    meshes, the deck and the results all use this one object and its geometry)."""
    cfg.validate()
    run_dir = Path(run_dir)
    for sub in ("meshes", "post", "figures"):
        (run_dir / sub).mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.toml", dump_toml(cfg))
    derived = derived or derive(cfg, population=population)
    g = derived.geometry
    write_stl(drum_mesh(cfg, g), run_dir / "meshes" / "drum.stl")          # world frame, for viewing
    engine = engine_meshes(cfg, g)                                         # LIGGGHTS' frame
    for name, mesh in engine.items():
        write_engine_stl(mesh, run_dir / "meshes" / f"{name}.stl")
    if population is not None:
        atomic_write_json(run_dir / POPULATION_FILE,
                          {"types": [{"type": k + 1, "diameter_m": float(dm), "count": int(n), "is_ball": bool(b)}
                                     for k, (dm, n, b) in enumerate(population)]}, indent=1)
    deck = build_deck(cfg, energy_lines=_energy_lines_fn(cfg), derived=derived, has_lifters="lifters" in engine,
                      ranks=stage_ranks(cfg, profile))
    deck.write(run_dir)
    return deck


def load_population(run_dir: str | Path):
    """The explicit population of a run folder (list of (diameter_m, count, is_ball)), or None."""
    p = Path(run_dir) / POPULATION_FILE
    if not p.exists():
        return None
    return [(t["diameter_m"], t["count"], t["is_ball"]) for t in json.loads(p.read_text())["types"]]


def launcher_command(profile: LiggghtsProfile, deck_name: str, log_name: str, n_ranks: int | None = None,
                     *, serial: bool = False) -> list[str]:
    """The full command line (profile.command: launcher prefix, {n} = n_ranks, default profile.n_ranks,
    + executable -in DECK -log LOG); EngineError if the launcher or the executable is not on PATH."""
    cmd = profile.command(deck_name, log_name, n_ranks, serial=serial)
    n_launcher = len(cmd) - len(profile.executable.split()) - 4     # the launcher's tokens come first
    tools = ([cmd[0]] if n_launcher else []) + [cmd[n_launcher]]
    for tool in tools:
        if shutil.which(tool) is None:
            raise EngineError(f"'{tool}' not found on PATH; {INSTALL_HINT}")
    return cmd


def _engine_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    return env


class _Progress:
    """tqdm bar over simulated time (s), fed with thermo step numbers."""

    def __init__(self, enabled: bool, total_s: float, dt: float, desc: str):
        self.dt, self.bar, self.last = dt, None, 0.0
        if enabled:
            from tqdm import tqdm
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
            _terminate(engine)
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
    cmd = launcher_command(profile, deck_name, log_name, n_ranks)
    screen_path = run_dir / (log_name + ".screen")
    prog = _Progress(profile.progress, n_steps * dt, dt, desc)
    t0 = time.perf_counter()
    in_thermo = False
    with safe_open_for_write(screen_path) as screen:
        proc = subprocess.Popen(cmd, cwd=run_dir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, errors="replace", bufsize=1, env=_engine_env(),
                                start_new_session=True, preexec_fn=child_setup(signal.SIGTERM))   # LIGGGHTS can print non-UTF-8 bytes on errors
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
            _terminate(proc)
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


def _terminate(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=grace_s)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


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
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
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
        _terminate(proc)
        return proc.returncode


def check_insertion(log_settle: Path, expected: dict[int, int], diameter_m) -> None:
    """Raise EngineError if insert/pack placed fewer particles of an atom type than asked (LIGGGHTS only
    warns, "Less insertions than requested"): the charge does not fit the insertion region.
    expected: {atom type: count its `fix ins<type>` must place} (Deck.inserted)."""
    from .logparse import inserted_per_fix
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
                  force: bool = False, on_settled: Callable[[Path], None] | None = None) -> RunResult:
    """Prepare, run both stages (with collision-energy extraction unless energy.mode = 'off'), collect.

    Returns the RunResult; the run folder holds everything even if a stage fails, and its
    summary.json quotes the error.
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
    """
    cfg.validate()
    d = derive(cfg, population=population)     # derived once: size check, meshes, decks, results
    check_size(cfg, population, force, derived=d)
    run_dir = Path(out_dir) if out_dir else default_run_dir(cfg)
    profile = profile or resolve_profile()
    claim_run_dir(run_dir, overwrite)
    try:
        deck = prepare_run(cfg, run_dir, population=population, profile=profile, derived=d)
    except BaseException:
        release_run_dir(run_dir)
        raise
    try:
        return _run_stages(cfg, run_dir, deck, d, profile, on_settled)
    finally:
        release_run_dir(run_dir)


def _run_stages(cfg: MillConfig, run_dir: Path, deck: Deck, d: Derived, profile: LiggghtsProfile,
                on_settled: Callable[[Path], None] | None = None) -> RunResult:
    """Both stages of a prepared run folder, then collect (also after a failure or interrupt)."""
    from .results import collect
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
        extractor = _start_extractor(run_dir, deck)
        walls["rotate"] = execute_stage(profile, run_dir, "rotate.in", deck.files["log_rotate"], deck.steps["rotate"],
                                        deck.steps["settle"], d.dt, "rotate", companion=extractor,
                                        n_ranks=ranks["rotate"])
        status = "complete"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except Exception as e:
        error = str(e) or type(e).__name__
        raise
    finally:
        t_ex = time.perf_counter()
        rc = _finish_extractor(extractor, run_dir, deck)
        if extractor is not None:
            walls["extract_after_engine"] = time.perf_counter() - t_ex
        _remove_forced_restarts(run_dir)
        result = collect(run_dir, cfg, deck, walls, status=status, extractor_rc=rc, profile=profile,
                         error=error, derived=d)
        restore_sigterm()
    return result


def _remove_forced_restarts(run_dir: Path) -> None:
    """LIGGGHTS writes restart_forced_liggghts_<step>.data when a signal stops it; pygrind never
    resumes a stage from it, so it is removed (post/settled.restart is the restart a run keeps)."""
    for f in Path(run_dir).glob("restart_forced_liggghts_*.data"):
        f.unlink(missing_ok=True)          # a link is removed itself, never followed
