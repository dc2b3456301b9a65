"""Child processes and signals: SIGTERM handled like Ctrl-C, so a scheduler's or `kill`'s stop runs
the same cleanup; the set-up and environment of pygrind's child processes.

Usage::

    with sigterm_as_interrupt():
        ...                  # SIGTERM raises Terminated (a KeyboardInterrupt) here

or, where a block cannot be re-indented, ``restore = install_sigterm_as_interrupt()`` and
``restore()`` in a ``finally``.  The handler is installed only in the main thread (Python delivers signals there; elsewhere the
context manager does nothing) and the previous handler is restored on exit.
"""
from __future__ import annotations

import contextlib
import os
import signal
import threading
from pathlib import Path
from typing import Callable, Iterator


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler, `kill`, a sweep stopping its points) handled like Ctrl-C: the engine is
    stopped, the extractor closes energy.h5 with complete = False, summary.json says 'interrupted'."""


def _raise_terminated(signum, frame):
    raise Terminated()


def in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def install_sigterm_as_interrupt() -> Callable[[], None]:
    """Make SIGTERM raise :class:`Terminated` (main thread only; elsewhere nothing changes);
    returns the function that restores the previous handler."""
    if not in_main_thread():
        return lambda: None
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    return lambda: signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread; the old handler is
    restored afterwards (also when the block raises)."""
    restore = install_sigterm_as_interrupt()
    try:
        yield
    finally:
        restore()


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM are noted instead of raising (main thread only), so a
    second stop (a scheduler's SIGTERM after a sweep's SIGINT, a second Ctrl-C) cannot cut short the
    writing of a run's record; on leaving, a noted signal raises KeyboardInterrupt (Terminated for
    SIGTERM; within a ``finally`` that already propagates an interrupt, it takes that one's place)."""
    if not in_main_thread():
        yield
        return
    noted: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: noted.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if noted:
        raise Terminated() if signal.SIGTERM in noted else KeyboardInterrupt()


def child_setup(sig: int) -> Callable[[], None]:
    """preexec_fn of a child pygrind starts (a sweep point's run, the cross-check's numpy DEM): the
    child gets the default action for `sig` back (a shell starting pygrind in the background leaves
    SIGINT ignored, and Python then never raises KeyboardInterrupt), and `sig` reaches it if pygrind
    dies, even by SIGKILL (prctl PR_SET_PDEATHSIG), so nothing runs on without its parent."""
    def setup():  # pragma: no cover - runs in the child between fork and exec
        signal.signal(sig, signal.SIG_DFL)
        try:
            import ctypes
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, sig)   # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    return setup


def python_child_env(drop: tuple[str, ...] = ()) -> dict[str, str]:
    """The environment of a child Python process of pygrind's (the extractor, a sweep point, the
    cross-check's numpy DEM): this one's without the variables in `drop`, with the entries of
    PYTHONPATH made absolute, so a child started in another folder imports the same pygrind."""
    env = {k: v for k, v in os.environ.items() if k not in drop}
    if env.get("PYTHONPATH"):
        env["PYTHONPATH"] = os.pathsep.join(str(Path(e).resolve()) if e else e
                                            for e in env["PYTHONPATH"].split(os.pathsep))
    return env
