"""Run small dense linear algebra with a single BLAS thread (threadpoolctl).

The matrices here are at most a few hundred wide; OpenBLAS's threads only add overhead, and on a
busy 2-core machine they made ``scipy.linalg.expm`` of a 156 x 156 matrix ~50x slower
(0.5 s instead of 0.01 s).
"""
from __future__ import annotations

from threadpoolctl import threadpool_limits


def single_blas_thread():
    """Context manager: BLAS limited to one thread inside the block."""
    return threadpool_limits(1, user_api="blas")
