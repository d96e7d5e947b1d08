"""The positioning work runs BLAS on one thread (see driverwom/positioning/blas.py)."""

import numpy  # noqa: F401  (loads the BLAS library threadpoolctl looks for)
from threadpoolctl import threadpool_info

from driverwom.positioning.blas import one_blas_thread


def blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_one_blas_thread_inside_and_the_previous_limit_after():
    before = blas_threads()
    assert before, "numpy's BLAS is not visible to threadpoolctl"
    with one_blas_thread():
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before
