"""Run small dense linear algebra with a single BLAS thread.

The matrices here are at most a few hundred wide; OpenBLAS's threads only add overhead, and on a
busy 2-core machine they made ``scipy.linalg.expm`` of a 156 x 156 matrix ~50x slower
(0.5 s instead of 0.01 s).  ``single_blas_thread()`` uses threadpoolctl when installed and
otherwise calls the OpenBLAS thread setters of the libraries numpy/scipy loaded (via ctypes).
Failure to find them is harmless (the code just runs with the default threading).
"""
from __future__ import annotations

import contextlib
import ctypes

_SETTERS: list | None = None
_NAMES = ("openblas_set_num_threads", "scipy_openblas_set_num_threads",
          "scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_")


def _find():
    global _SETTERS
    if _SETTERS is not None:
        return _SETTERS
    found = []
    try:
        paths = {ln.split()[-1] for ln in open("/proc/self/maps") if "openblas" in ln.lower()
                 and ln.split()[-1].startswith("/")}
    except OSError:
        paths = set()
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for name in _NAMES:
            if hasattr(lib, name):
                setter = getattr(lib, name)
                getter = getattr(lib, name.replace("set_num_threads", "get_num_threads"), None)
                found.append((setter, getter))
                break
    _SETTERS = found
    return found


@contextlib.contextmanager
def single_blas_thread():
    try:
        import threadpoolctl  # type: ignore
    except ImportError:
        threadpoolctl = None
    if threadpoolctl is not None:
        with threadpoolctl.threadpool_limits(1, user_api="blas"):
            yield
        return
    pairs = _find()
    old = []
    for setter, getter in pairs:
        try:
            old.append(int(getter()) if getter is not None else None)
            setter(1)
        except Exception:  # pragma: no cover - exotic builds
            old.append(None)
    try:
        yield
    finally:
        for (setter, _), n in zip(pairs, old):
            if n is not None:
                setter(n)
