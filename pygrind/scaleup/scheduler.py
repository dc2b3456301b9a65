"""Running a sweep's points on this machine: ``cores // procs_per_point`` at a time, one progress
bar, what it will cost, a clean stop.

Each point is a normal `pygrind run CONDITION --out points/NAME` in a process of its own, with the
sweep's LIGGGHTS profile (:mod:`pygrind.engine.profile`: the user's profile file, environment,
``--profile``, ``--launcher``) on procs_per_point ranks without progress bars, written to
points/NAME/profile.toml and passed as the run's ``--profile``; none of the profile's environment
variables reach the point (its profile file is the whole of its machine settings).

Complete points are skipped; incomplete folders (failed, interrupted, killed) are moved to
NAME.failed-N and re-run.  A point is started under the sweep folder's lock
(:class:`pygrind.scaleup.status.SweepLock`), which is held until the point's run holds its own
``run.lock``: another sweep on the same folder then sees it running and leaves it alone.

Before the points start, the projected wall time is printed from the throughput of the finished
points of the same sweep folder (a resumed sweep), and again for the rest when the first point of
this call finishes (:mod:`pygrind.scaleup.cost`), each with where its number comes from.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from tqdm import tqdm

from ..config import ConfigError, MillConfig
from ..engine.profile import ENV_FIELDS, PROFILE_ENV, LiggghtsProfile, check_field, resolve_profile
from ..errors import UserError
from ..fileio import atomic_write_text, safe_open_for_write
from ..quantities import mill_quantities
from ..runfolder import LOCK_FILE
from ..signals import child_setup, install_sigterm_as_interrupt, python_child_env
from ..validation import check, check_type, integer
from .cost import format_duration, point_work, project
from .spec import SweepSpec, default_sweep_dir, load_sweep
from .status import (COMPLETE, MISSING, POINT_LOG, RUNNING, SweepLock, SweepResult, move_aside, point_error,
                     point_status, prepare_sweep_dir, write_status)

PROFILE_FILE = "profile.toml"
#: variables a point's process must not see: its profile file is the whole of its machine settings
PROFILE_ENV_VARS = (PROFILE_ENV, *ENV_FIELDS)
#: seconds a starting point may take to claim its run folder (imports, validation) before the
#: sweep folder's lock is let go anyway
CLAIM_TIMEOUT_S = 120.0


def point_profile(spec: SweepSpec, profile: LiggghtsProfile | None = None,
                  launcher: str | None = None) -> LiggghtsProfile:
    """The LIGGGHTS profile of every point: `profile` (None: resolve_profile()) with the launcher
    replaced if given, on spec.procs_per_point ranks, no progress bars."""
    if launcher is not None:
        check_field("--launcher", "launcher", launcher)
    return (profile or resolve_profile()).with_(launcher=launcher, n_ranks=spec.procs_per_point, progress=False)


def point_command(cond_toml: Path, point_dir: Path, python: str = sys.executable,
                  profile: LiggghtsProfile | None = None) -> list[str]:
    """argv of one point: `pygrind run COND --out DIR --no-progress`, with the point's profile file
    (point_dir/profile.toml, written by the caller) and its rank count if a profile is given."""
    cmd = [python, "-m", "pygrind", "run", str(cond_toml), "--out", str(point_dir), "--no-progress"]
    if profile is not None:
        cmd += ["--profile", str(Path(point_dir) / PROFILE_FILE), "--np", str(profile.n_ranks)]
    return cmd


def child_env(drop: tuple[str, ...] = PROFILE_ENV_VARS) -> dict[str, str]:
    """The environment of a point's process (started in the sweep folder): this one's without
    `drop`, PYTHONPATH absolute (pygrind.signals.python_child_env)."""
    return python_child_env(drop)


def sim_seconds(cfg: MillConfig) -> float:
    s = cfg.sim
    return s.settle_time_s + s.stabilization_time_s + s.record_time_s


# ----------------------------------------------------------------------------- processes
def _descendants(pid: int) -> list[int]:
    """All processes below pid (Linux /proc), e.g. the LIGGGHTS and extractor sessions of a runner."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat[stat.rindex(")") + 2:].split()[1])
        children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _start_time(pid: int) -> str | None:
    """Kernel start time of pid (field 22 of /proc/PID/stat): tells a process from a reused pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat[stat.rindex(")") + 2:].split()[19]


def _kill_if_same(pid: int, start: str | None) -> None:
    if start is not None and _start_time(pid) == start:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


class _LogTail:
    """Incremental reader of a running point's LIGGGHTS logs: simulated time reached (s)."""

    def __init__(self, point_dir: Path, dt: float):
        self.dir, self.dt, self.pos, self.step, self.rest = point_dir, dt, {}, 0, {}

    def sim_time(self) -> float:
        for name in ("log.settle", "log.rotate"):
            p = self.dir / name
            try:
                with open(p, "rb") as f:
                    f.seek(self.pos.get(name, 0))
                    chunk = f.read()
                    self.pos[name] = f.tell()
            except OSError:
                continue
            text = self.rest.get(name, "") + chunk.decode(errors="replace")
            lines = text.split("\n")
            self.rest[name] = lines.pop()
            for ln in lines:
                tok = ln.split()
                if len(tok) >= 5 and tok[0].isdigit():
                    try:
                        [float(t) for t in tok[1:5]]
                    except ValueError:
                        continue
                    self.step = max(self.step, int(tok[0]))
        return self.step * self.dt


@dataclass
class _Job:
    point: Any
    proc: subprocess.Popen
    tail: _LogTail
    total_s: float
    log: Any
    credited: float = 0.0


def _spawn(p, sd: Path, python: str, profile: LiggghtsProfile) -> tuple[subprocess.Popen, Any]:
    """Start `pygrind run` of one point (its folder holds only profile.toml and sweep-point.log,
    the companions `pygrind run` accepts in a new run folder) and wait until it holds run.lock."""
    pdir = sd / "points" / p.name
    pdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(pdir / PROFILE_FILE, profile.to_toml())
    log = safe_open_for_write(pdir / POINT_LOG)
    cmd = point_command((sd / "conditions" / f"{p.name}.toml").resolve(), pdir.resolve(), python, profile)
    proc = subprocess.Popen(cmd, cwd=sd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True, preexec_fn=child_setup(signal.SIGINT), env=child_env())
    t0 = time.monotonic()
    while not (pdir / LOCK_FILE).exists() and proc.poll() is None and time.monotonic() - t0 < CLAIM_TIMEOUT_S:
        time.sleep(0.05)
    return proc, log


def _stop(jobs: list[_Job], grace_s: float = 120.0) -> None:
    """SIGINT each point (its runner stops LIGGGHTS and writes status 'interrupted'); whatever of a
    point (runner, LIGGGHTS, extractor) is still alive after grace_s gets SIGKILL."""
    tree = {}
    for j in jobs:
        if j.proc.poll() is None:
            tree[j.proc.pid] = [(p, _start_time(p)) for p in _descendants(j.proc.pid)]
            try:
                os.kill(j.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    t0 = time.monotonic()
    for j in jobs:
        try:
            j.proc.wait(timeout=max(0.1, grace_s - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            for pid in [j.proc.pid] + _descendants(j.proc.pid):
                _kill_if_same(pid, _start_time(pid))
            j.proc.wait()
        for pid, start in tree.get(j.proc.pid, []):      # orphans left by a killed runner
            _kill_if_same(pid, start)


# ----------------------------------------------------------------------------- cost lines
def _cost_before(sd: Path, todo: list, slots: int) -> str:
    works = [point_work(p.cfg) for p in todo]
    try:
        return "cost: " + project(works, sd, slots).describe()
    except UserError:
        return (f"cost: {len(todo)} point(s), {sum(works):.3g} particle-steps, {min(slots, len(todo))} at a time; "
                f"no finished point in {sd} yet to measure a throughput on: the projection follows when "
                f"the first point finishes")


def _cost_rest(sd: Path, first: str, wall_s: float, queue: list, running: list[_Job], slots: int) -> str | None:
    works = [point_work(p.cfg) for p in queue]
    left = [point_work(j.point.cfg) * max(0.0, 1.0 - j.credited / j.total_s) for j in running if j.total_s > 0]
    if not queue and (not running or sum(left) < 0.05 * max(point_work(j.point.cfg) for j in running)):
        return None                      # only points about to finish are left: nothing to project
    works += left
    try:
        pr = project(works, sd, slots)
    except UserError:
        return None
    return (f"cost: {first} finished after {format_duration(wall_s)}; the rest ({len(queue)} to start, "
            f"{len(running)} running): " + pr.describe())


# ----------------------------------------------------------------------------- the runner
def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_sweep(sweep: SweepSpec | str | Path, sweep_dir: str | Path | None = None, cores: int | None = None,
              only: list[str] | None = None, progress: bool = True, python: str = sys.executable,
              launcher: str | None = None, poll_s: float = 1.0, profile: LiggghtsProfile | None = None,
              log: Callable[[str], None] | None = None, quick: bool = False,
              base_overrides: dict | None = None) -> SweepResult:
    """Run every unfinished point of a sweep (a SweepSpec, or a sweep file loaded with quick and
    base_overrides), at most cores // procs_per_point at a time, one progress bar; returns the
    SweepResult (points, their status and run folders, what ran, what was moved aside, the cost).

    Each point runs with point_profile(spec, profile, launcher): `profile` (None: resolve_profile())
    on procs_per_point ranks, its launcher replaced by `launcher` if given.

    Complete points are skipped, so are points another sweep is running; incomplete folders
    (failed, interrupted, killed) are moved to NAME.failed-N and re-run.  Ctrl-C / SIGTERM stop the
    running points cleanly (their folders say 'interrupted') and re-raise KeyboardInterrupt.
    sweep.json is rewritten after every change.  log: where the cost lines go (default stderr
    when progress, else nowhere; they are also in the result's ``cost``).
    """
    if not isinstance(sweep, SweepSpec):
        check_type("sweep", sweep, (str, Path), "a SweepSpec or the path of a sweep file")
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep, quick, base_overrides)
    say = log if log is not None else (_stderr if progress else (lambda s: None))
    prof = point_profile(spec, profile, launcher)
    cores = spec.cores if cores is None else check("cores", cores, integer(1, 100000), ConfigError)
    if cores < spec.procs_per_point:
        raise ConfigError(f"cores = {cores} is below procs_per_point = {spec.procs_per_point}; "
                          f"allowed [{spec.procs_per_point}, inf)")
    slots = max(1, cores // spec.procs_per_point)
    selected = spec.points if not only else [spec.point(n) for n in only]
    sd = prepare_sweep_dir(spec, sweep_dir or default_sweep_dir(spec))
    moved: dict[str, str] = {}
    todo, skipped = [], []
    with SweepLock(sd):
        for p in selected:
            pdir = sd / "points" / p.name
            st = point_status(pdir, p.cfg)
            if st in (COMPLETE, RUNNING):
                skipped.append(p.name)
                continue
            if st != MISSING:
                moved[p.name] = str(move_aside(pdir))
            todo.append(p)
        write_status(spec, sd)
    cost: list[str] = []

    def note(msg: str) -> None:
        cost.append(msg)
        if bar is not None:
            bar.write(msg, file=sys.stdout)
        else:
            say(msg)

    bar = None
    if todo:
        note(_cost_before(sd, todo, slots))
    if progress and todo:
        bar = tqdm(total=round(sum(sim_seconds(p.cfg) for p in todo), 3), desc=f"sweep {spec.name}",
                   unit="sim-s", file=sys.stderr,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim-s "
                              "[{elapsed}<{remaining}] {postfix}")
    queue = list(todo)
    running: list[_Job] = []
    ran: list[str] = []
    extra: dict[str, dict] = {}
    done = 0
    t_start = time.monotonic()
    restore_sigterm = install_sigterm_as_interrupt()
    try:
        while queue or running:
            while queue and len(running) < slots:
                p = queue.pop(0)
                job = _start_point(spec, p, sd, python, prof, moved)
                if job is None:
                    skipped.append(p.name)
                    if bar is not None:
                        bar.update(sim_seconds(p.cfg))
                    continue
                running.append(job)
                ran.append(p.name)
            if not running:
                break
            time.sleep(poll_s)
            changed = False
            for j in list(running):
                rc = j.proc.poll()
                reached = min(j.tail.sim_time(), j.total_s) if rc is None else j.total_s
                if bar is not None and reached > j.credited:
                    bar.update(reached - j.credited)
                j.credited = max(j.credited, reached)
                if rc is None:
                    continue
                j.log.close()
                pdir = sd / "points" / j.point.name
                if point_status(pdir, j.point.cfg) != COMPLETE:
                    extra[j.point.name] = {"error": f"exit code {rc}: {point_error(pdir)}"}
                running.remove(j)
                done += 1
                changed = True
                if done == 1:
                    msg = _cost_rest(sd, j.point.name, time.monotonic() - t_start, queue, running, slots)
                    if msg:
                        note(msg)
            if bar is not None:
                bar.set_postfix_str(f"points {done}/{len(todo)} done, {len(running)} running")
            if changed:
                write_status(spec, sd, extra)
    except KeyboardInterrupt:
        _stop(running)
        for j in running:
            j.log.close()
        write_status(spec, sd, extra)
        raise
    finally:
        if bar is not None:
            bar.close()
        restore_sigterm()
    doc = write_status(spec, sd, extra)
    return SweepResult(sd, doc, ran, skipped, moved, cost, selected=[p.name for p in selected])


def _start_point(spec: SweepSpec, p, sd: Path, python: str, prof: LiggghtsProfile,
                 moved: dict[str, str]) -> _Job | None:
    """Start one point under the sweep folder's lock: None if it is complete or running by now
    (another sweep on the folder); an incomplete folder left since is moved aside first."""
    pdir = sd / "points" / p.name
    with SweepLock(sd):
        st = point_status(pdir, p.cfg)
        if st in (COMPLETE, RUNNING):
            return None
        if st != MISSING:
            moved[p.name] = str(move_aside(pdir))
        proc, log = _spawn(p, sd, python, prof)
        write_status(spec, sd)
    return _Job(p, proc, _LogTail(pdir, mill_quantities(p.cfg).dt), sim_seconds(p.cfg), log)
