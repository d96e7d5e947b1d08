"""One BLAS thread for the positioning work.

Every array the engine multiplies is small (the grid filter's blur: tens of cells by a few
hundred; the Kalman filters' 4 x 4), and OpenBLAS spreading such products over the cores only
adds its threads' hand-offs: more CPU for the same wall time (docs/evaluate.md has the
numbers). On a robot those spare cycles belong to jiwyd; in ``evaluate`` to the other worker
processes.
threadpoolctl sets the limit at run time, whatever BLAS numpy was built with, where an
environment variable would have to be set before numpy is first imported.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits


def one_blas_thread() -> threadpool_limits:
    """Limit BLAS to one thread in this process; a context manager that restores the previous
    limits on exit, or a plain call that keeps the limit for the process's lifetime."""
    return threadpool_limits(limits=1, user_api="blas")
