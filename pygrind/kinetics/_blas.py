"""Run small dense linear algebra with a single BLAS thread (threadpoolctl).

The matrices here are at most a few hundred wide; OpenBLAS's threads only add overhead, and on a
busy machine they slow ``scipy.linalg.expm`` down by orders of magnitude.
"""
from __future__ import annotations

from threadpoolctl import threadpool_limits


def single_blas_thread():
    """Context manager: BLAS limited to one thread inside the block."""
    return threadpool_limits(1, user_api="blas")
