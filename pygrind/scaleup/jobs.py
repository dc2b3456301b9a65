"""A sweep on a SLURM cluster: the job files, submission of the points not yet complete, and the
points' state from squeue/sacct and their run folders (docs/cluster.md).

Job files (SWEEP_DIR/jobs/, or the folder given to --emit-jobs)::

    commands.txt        one shell command per point (`pygrind sweep ... --only NAME`), for any runner
    points.txt          array task index -> point name
    sweep_array.sbatch  the SLURM job array: task i runs point i of points.txt
    submissions.json    --submit: every submission (job id, task index -> point, time)
    logs/               the tasks' output, pg-SWEEP-JOBID_TASK.out

Each task runs its point through `pygrind sweep SWEEP.toml --out SWEEP_DIR --only NAME`, so it skips
a complete point, moves an incomplete one aside and updates sweep.json under the sweep folder's lock
like a local sweep.  The batch script evaluates nothing: the point names are plain names (letters,
digits, '-', '_', '.'), the [cluster] values (partition, account, time, modules) matched strict
patterns (:func:`pygrind.scaleup.spec.parse_cluster`), and everything else in it (Python, paths,
--launcher, --profile, --set) comes from the command line that wrote it, each word shell-quoted.
The programs of a point come from its LIGGGHTS profile where the task runs: --profile if given,
else the user's profile file and environment there (sbatch passes the submitting environment on).
"""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..engine.profile import check_field
from ..errors import RunFolderBusy, UserError
from ..fileio import ATOMIC_PARTS, atomic_write_json, atomic_write_text, claim_output_dir, read_json
from ..runfolder import safe_subdir
from .scheduler import child_env
from .spec import SweepSpec, default_sweep_dir, load_sweep
from .status import (COMPLETE, MISSING, RUNNING, SweepLock, SweepResult, move_aside, point_state, point_status,
                     prepare_sweep_dir, read_status, refresh_status, write_status)

JOBS_DIR = "jobs"
SUBMISSIONS = "submissions.json"
SCRIPT = "sweep_array.sbatch"
#: what a path written into an #SBATCH line may hold (sbatch reads those lines itself, no shell)
SBATCH_PATH_RE = re.compile(r"^[A-Za-z0-9_./+\-=:,@]+\Z")
RESUBMIT_STATES = ("missing", "failed", "killed")
#: what a jobs folder holds
JOBS_OUTPUTS = ("commands.txt", "points.txt", SCRIPT, SUBMISSIONS, "logs", ATOMIC_PARTS)


def _log_pattern(spec: SweepSpec, jd: Path) -> str:
    return str(jd / "logs" / f"pg-{spec.name}-%A_%a.out")


def task_log(spec_name: str, jobs_dir: Path, job: str, task: int | str) -> Path:
    return jobs_dir / "logs" / f"pg-{spec_name}-{job}_{task}.out"


def point_argv(spec: SweepSpec, sd: Path, python: str, name: str, profile_file: str | Path | None = None,
               launcher: str | None = None) -> list[str]:
    """The command of one point inside a job: `pygrind sweep SWEEP.toml --out SD --only NAME` on
    procs_per_point ranks and cores, without progress bars, with the sweep's --quick and --set."""
    if not spec.source_path:
        raise UserError("cluster jobs need a sweep loaded from a file (load_sweep)")
    cmd = [python, "-m", "pygrind.cli.sweep", "sweep", spec.source_path, "--out", str(sd), "--only", name,
           "--cores", str(spec.procs_per_point), "--np", str(spec.procs_per_point), "--no-progress"]
    if spec.quick:
        cmd.append("--quick")
    for k, v in spec.base_overrides.items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    if launcher is not None:
        cmd += ["--launcher", check_field("--launcher", "launcher", launcher)]
    if profile_file is not None:
        cmd += ["--profile", str(Path(profile_file).resolve())]
    return cmd


def sbatch_script(spec: SweepSpec, sd: Path, jd: Path, python: str, profile_file: str | Path | None = None,
                  launcher: str | None = None) -> str:
    """The job-array script: #SBATCH lines from the validated [cluster] values, `module load` of its
    modules, then task i runs point i; nothing in it is evaluated."""
    for what, path in (("sweep folder", sd), ("jobs folder", jd)):
        if not SBATCH_PATH_RE.match(str(path)):
            raise UserError(f"{what} {path}: SLURM's #SBATCH lines take paths of letters, digits and "
                            f"_ . / + - = : , @ only; choose another --out")
    n = len(spec.points)
    cl = spec.cluster
    throttle = cl.get("max_parallel", 0)
    q = shlex.quote
    lines = ["#!/bin/bash",
             f"# pygrind sweep {spec.name}: one array task per point ({n} points, jobs/points.txt).",
             f"# `pygrind sweep {spec.name}.toml --submit` submits it with --array set to the points not yet complete.",
             f"#SBATCH --job-name=pg-{spec.name}",
             f"#SBATCH --array=0-{n - 1}" + (f"%{throttle}" if throttle else ""),
             f"#SBATCH --ntasks={spec.procs_per_point}",
             f"#SBATCH --output={_log_pattern(spec, jd)}"]
    for k in ("partition", "account", "time"):
        if k in cl:
            lines.append(f"#SBATCH --{k}={cl[k]}")
    lines += ["set -eo pipefail"]
    if cl.get("modules"):
        lines += ["if ! type module >/dev/null 2>&1; then",
                  "  for f in /etc/profile.d/lmod.sh /etc/profile.d/modules.sh; do [ -r \"$f\" ] && . \"$f\" && break; done",
                  "fi",
                  "module load " + " ".join(q(m) for m in cl["modules"])]
    names = " ".join(q(p.name) for p in spec.points)
    argv = point_argv(spec, sd, python, "NAME", profile_file, launcher)
    i = argv.index("--only") + 1
    cmd = " ".join(q(a) for a in argv[:i]) + ' "$POINT" ' + " ".join(q(a) for a in argv[i + 1:])
    lines += ["set -u",
              f"POINTS=({names})",
              'POINT="${POINTS[$SLURM_ARRAY_TASK_ID]}"',
              f"cd {q(str(sd))}",
              'echo "pygrind sweep: task $SLURM_ARRAY_TASK_ID of job $SLURM_ARRAY_JOB_ID runs point $POINT on $(hostname)"',
              f"exec {cmd}", ""]
    return "\n".join(lines)


def emit_jobs(spec: SweepSpec, sweep_dir: str | Path, jobs_dir: str | Path | None = None,
              python: str | None = None, profile_file: str | Path | None = None,
              launcher: str | None = None) -> dict[str, Path]:
    """Write one command per point (commands.txt), the index of the points (points.txt) and the
    SLURM job-array script (sweep_array.sbatch); submit nothing."""
    if launcher is not None:
        check_field("--launcher", "launcher", launcher)
    if jobs_dir is not None:
        claim_output_dir(jobs_dir, JOBS_OUTPUTS, "--emit-jobs", create=False)
    sd = prepare_sweep_dir(spec, sweep_dir).resolve()
    jd = claim_output_dir(jobs_dir if jobs_dir is not None else sd / JOBS_DIR, JOBS_OUTPUTS, "--emit-jobs").resolve()
    safe_subdir(jd, "logs")
    py = python or sys.executable
    lines = [" ".join(shlex.quote(c) for c in point_argv(spec, sd, py, p.name, profile_file, launcher))
             for p in spec.points]
    atomic_write_text(jd / "commands.txt", "\n".join(lines) + "\n")
    atomic_write_text(jd / "points.txt", "".join(f"{i}\t{p.name}\n" for i, p in enumerate(spec.points)))
    atomic_write_text(jd / SCRIPT, sbatch_script(spec, sd, jd, py, profile_file, launcher))
    os.chmod(jd / SCRIPT, 0o755)
    return {"commands": jd / "commands.txt", "points": jd / "points.txt", "sbatch": jd / SCRIPT}


# ----------------------------------------------------------------------------- SLURM
def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise UserError(f"{name} not found on PATH: a sweep on SLURM needs its client commands (sbatch, "
                        f"squeue, sacct) - on a cluster's login node, or the local test cluster "
                        f"(bash scripts/slurm_local.sh up; export SLURM_CONF=...; docs/cluster.md)")
    return path


def _run(argv: list[str], timeout: float = 60.0, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL, env=env)


def task_states(job_ids: list[str]) -> dict[tuple[str, int], str]:
    """(array job id, task index) -> SLURM state of every task of these jobs squeue still knows
    (pending, running, and finished ones within MinJobAge), then sacct for the others (its
    accounting may be disabled: then those tasks are simply unknown)."""
    out: dict[tuple[str, int], str] = {}
    if not job_ids:
        return out
    squeue = shutil.which("squeue")
    for job in job_ids:          # one call per job: squeue fails on a job id it forgot
        if squeue is None:
            break
        try:
            r = _run([squeue, "-h", "-r", "-t", "all", "-j", job, "-o", "%F|%K|%T"])
        except (OSError, subprocess.TimeoutExpired):
            continue
        for ln in r.stdout.splitlines():
            parts = ln.strip().split("|")
            if len(parts) == 3 and parts[1].isdigit():
                out[(parts[0], int(parts[1]))] = parts[2]
    sacct = shutil.which("sacct")
    if sacct is not None:
        try:
            r = _run([sacct, "-n", "-P", "-X", "-j", ",".join(job_ids), "--format=JobID,State"])
        except (OSError, subprocess.TimeoutExpired):
            r = None
        for ln in (r.stdout.splitlines() if r is not None and r.returncode == 0 else []):
            parts = ln.strip().split("|")
            m = re.match(r"^(\d+)_(\d+)$", parts[0]) if len(parts) >= 2 else None
            if m and (m.group(1), int(m.group(2))) not in out:
                out[(m.group(1), int(m.group(2)))] = parts[1].split()[0] if parts[1] else ""
    return out


def read_submissions(sd: Path) -> list[dict]:
    f = sd / JOBS_DIR / SUBMISSIONS
    if not f.exists() and not f.is_symlink():
        return []
    try:
        d = read_json(f, "the record of the sweep's SLURM jobs")
    except UserError as e:
        raise UserError(f"{e}; fix or remove it") from None
    subs = d.get("submissions") if isinstance(d, dict) else None
    return [s for s in subs if isinstance(s, dict)] if isinstance(subs, list) else []


def slurm_tasks(sd: Path, name: str | None = None) -> dict[str, dict]:
    """point -> its latest SLURM task {'job', 'task', 'state' (None: unknown to SLURM by now), 'log'}."""
    subs = read_submissions(sd)
    latest: dict[str, dict] = {}
    for s in subs:
        for idx, point in (s.get("points") or {}).items():
            latest[point] = {"job": str(s["job_id"]), "task": int(idx), "jobs_dir": s.get("jobs_dir")}
    states = task_states(sorted({v["job"] for v in latest.values()}, key=lambda j: (len(j), j)))
    sname = name or (read_status(sd).get("name") if (sd / "sweep.json").exists() else sd.name)
    out = {}
    for point, t in latest.items():
        jd = Path(t["jobs_dir"]) if t.get("jobs_dir") else sd / JOBS_DIR
        out[point] = {"job": t["job"], "task": t["task"], "state": states.get((t["job"], t["task"])),
                      "log": str(task_log(sname, jd, t["job"], t["task"]))}
    return out


def sweep_status(sweep_dir: str | Path, write: bool = True) -> SweepResult:
    """Every point of a sweep folder with its state - queued, running, done, failed (with the
    task's log) or killed - from its run folder and, for submitted points, squeue/sacct; sweep.json
    is rewritten with it (if write and the folder's lock can be had)."""
    sd = Path(sweep_dir)
    read_status(sd)                                    # a sweep folder, or a clear error
    slurm = slurm_tasks(sd) if read_submissions(sd) else None
    try:
        doc = refresh_status(sd, slurm, write=write)
    except RunFolderBusy:
        doc = refresh_status(sd, slurm, write=False)
    return SweepResult(sd, doc)


@dataclass
class Submission:
    job_id: str | None                  # None: nothing to submit
    points: dict[int, str] = field(default_factory=dict)    # array task index -> point
    script: Path | None = None
    array: str = ""
    moved: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"job_id": self.job_id, "points": {str(k): v for k, v in self.points.items()},
                "script": str(self.script) if self.script else None, "array": self.array, "moved": self.moved}


def submit_sweep(sweep: SweepSpec | str | Path, sweep_dir: str | Path | None = None, *,
                 python: str | None = None, profile_file: str | Path | None = None,
                 launcher: str | None = None, quick: bool = False, base_overrides: dict | None = None,
                 only: list[str] | None = None) -> SweepResult:
    """Submit one SLURM array task per point not yet complete nor queued or running (missing,
    failed or killed), record the job in jobs/submissions.json and return the sweep's state
    (``submitted``: job id, task index -> point).  Incomplete folders of those points are moved
    aside first (the task would do so too; a killed run's run.lock from another node cannot be
    checked there)."""
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep, quick, base_overrides)
    sbatch = _tool("sbatch")
    sd = Path(sweep_dir or default_sweep_dir(spec))
    files = emit_jobs(spec, sd, python=python, profile_file=profile_file, launcher=launcher)
    sd = sd.resolve()
    slurm = slurm_tasks(sd, spec.name) if read_submissions(sd) else {}
    wanted = set(only or [p.name for p in spec.points])
    for n in wanted:
        spec.point(n)
    send: dict[int, str] = {}
    moved: dict[str, str] = {}
    with SweepLock(sd):
        for i, p in enumerate(spec.points):
            if p.name not in wanted:
                continue
            pdir = sd / "points" / p.name
            st = point_status(pdir, p.cfg)
            sl = slurm.get(p.name) or {}
            lock_host = None
            if st == RUNNING:
                from ..runfolder import read_lock
                lock_host = (read_lock(pdir) or {}).get("host")
            if point_state(st, sl.get("state"), lock_host) not in RESUBMIT_STATES:
                continue
            if st not in (MISSING, COMPLETE):
                moved[p.name] = str(move_aside(pdir))
            send[i] = p.name
        if not send:
            doc = write_status(spec, sd, slurm=slurm or None)
            return SweepResult(sd, doc, moved=moved, submitted=Submission(None).to_dict())
        throttle = spec.cluster.get("max_parallel", 0)
        array = ",".join(str(i) for i in sorted(send)) + (f"%{throttle}" if throttle else "")
        # sbatch hands its environment to the tasks (the LIGGGHTS profile's variables included);
        # PYTHONPATH made absolute, as the tasks start in the sweep folder
        r = _run([sbatch, "--parsable", f"--array={array}", str(files["sbatch"])], timeout=120, env=child_env(()))
        if r.returncode != 0:
            raise UserError(f"sbatch refused the sweep's job array ({files['sbatch']}): "
                            f"{(r.stderr or r.stdout).strip()[:500]}")
        job_id = r.stdout.strip().split(";")[0]
        if not job_id.isdigit():
            raise UserError(f"sbatch answered {r.stdout.strip()!r}; expected a job id")
        subs = read_submissions(sd)
        subs.append({"job_id": job_id, "array": array, "points": {str(i): n for i, n in sorted(send.items())},
                     "script": str(files["sbatch"]), "jobs_dir": str(files["sbatch"].parent),
                     "submitted_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        atomic_write_json(sd / JOBS_DIR / SUBMISSIONS, {"submissions": subs})
        jd = files["sbatch"].parent
        for i, n in send.items():
            slurm[n] = {"job": job_id, "task": i, "state": "PENDING", "log": str(task_log(spec.name, jd, job_id, i))}
        doc = write_status(spec, sd, slurm=slurm)
    sub = Submission(job_id, send, files["sbatch"], array, moved)
    return SweepResult(sd, doc, moved=moved, submitted=sub.to_dict())
