"""The one way pygrind starts LIGGGHTS: the LIGGGHTS profile's launcher and executable on a deck, in
the deck's folder, with the environment Open MPI needs when run as root, in a process session of its
own that is stopped with its parent (pygrind.signals.child_setup); and the way to stop it.

The program and its launcher come only from the profile (:mod:`pygrind.engine.profile`: profile
file, environment, command line), never from a condition file.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
from pathlib import Path

from ..errors import EngineError
from ..signals import child_setup
from .profile import LiggghtsProfile

INSTALL_HINT = ("install it with: sudo apt-get update && sudo apt-get install -y --no-install-recommends "
                "liggghts   (Debian package; brings /usr/bin/liggghts and Open MPI's mpirun)")


def engine_command(profile: LiggghtsProfile, deck_name: str, log_name: str, n_ranks: int | None = None, *,
                   serial: bool = False, screen: str | None = None) -> list[str]:
    """The full command line: the profile's launcher prefix ({n} = n_ranks, default profile.n_ranks)
    + executable -in DECK -log LOG (+ -echo none -screen SCREEN with `screen`, a file in the run
    folder: LIGGGHTS' -screen none crashes it in mesh set-up). EngineError if the launcher or the
    executable is not on PATH."""
    cmd = profile.command(deck_name, log_name, n_ranks, serial=serial)
    n_launcher = len(cmd) - len(profile.executable.split()) - 4     # the launcher's tokens come first
    for tool in ([cmd[0]] if n_launcher else []) + [cmd[n_launcher]]:
        if shutil.which(tool) is None:
            raise EngineError(f"'{tool}' not found on PATH; {INSTALL_HINT}")
    return cmd + (["-echo", "none", "-screen", screen] if screen else [])


def engine_env() -> dict[str, str]:
    """The environment of a LIGGGHTS run: this process's, with Open MPI allowed to run as root (CI,
    containers) and to place more ranks than cores."""
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    return env


def start_engine(profile: LiggghtsProfile, run_dir: str | Path, deck_name: str, log_name: str,
                 n_ranks: int | None = None, *, serial: bool = False, screen: str | None = None,
                 stdout=subprocess.PIPE) -> subprocess.Popen:
    """Start LIGGGHTS on run_dir/deck_name (cwd run_dir); its screen output goes to `stdout` (default
    a pipe of text lines, for progress) or, with `screen`, to that file. The process leads a session
    of its own (stop_engine stops the whole launcher tree) and gets SIGTERM when its parent dies."""
    cmd = engine_command(profile, deck_name, log_name, n_ranks, serial=serial, screen=screen)
    return subprocess.Popen(cmd, cwd=run_dir, stdout=subprocess.DEVNULL if screen else stdout,
                            stderr=subprocess.STDOUT, text=True, errors="replace", bufsize=1, env=engine_env(),
                            start_new_session=True, preexec_fn=child_setup(signal.SIGTERM))


def stop_engine(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """Stop a started engine's session: SIGTERM, then SIGKILL after grace_s; waits for it."""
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


def run_engine(profile: LiggghtsProfile, run_dir: str | Path, deck_name: str, log_name: str,
               n_ranks: int | None = None, *, serial: bool = False, screen: str = "screen.txt",
               timeout_s: float | None = None) -> int:
    """Run LIGGGHTS to the end (start_engine with its screen output in run_dir/screen); returns the
    exit code. Stopped (and the exception re-raised) on an interrupt or after timeout_s."""
    proc = start_engine(profile, run_dir, deck_name, log_name, n_ranks, serial=serial, screen=screen)
    try:
        return proc.wait(timeout=timeout_s)
    except BaseException:
        stop_engine(proc)
        raise
