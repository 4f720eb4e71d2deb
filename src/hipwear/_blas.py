"""One BLAS thread for the code that needs it (``threadpoolctl``).

A ``ThreadpoolController`` is made once, on first use (numpy's BLAS is loaded by then), so
entering the context costs ≈ 0.04 ms instead of ≈ 0.5 ms for ``threadpool_limits``.

:func:`pin_one_thread` limits the whole process (and the processes it starts) to one BLAS
thread. The solver's parallelism is its processes (a cycle's segments, a sweep's cases), one
core each; a BLAS pool beside them only competes for those cores. On the 2-core machine an
unpinned ``hipwear study`` at 256² took 73–110 s a later update where the benchmark (pinned)
took 24–30 s: each process's idle OpenBLAS thread kept a core half busy (session 39).
"""

from __future__ import annotations

import os

_CONTROLLER = None

#: Environment variables by which a user sets the BLAS threads; set, they are respected.
USER_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                         "BLIS_NUM_THREADS")


def one_blas_thread():
    """A context in which the loaded BLAS libraries use one thread."""
    global _CONTROLLER
    if _CONTROLLER is None:
        import threadpoolctl

        _CONTROLLER = threadpoolctl.ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")  # in force until its context ends


def pin_one_thread(force: bool = False) -> bool:
    """Limit this process's BLAS to one thread from now on, and the processes it starts
    (through ``OPENBLAS_NUM_THREADS``). Unless ``force``, a user's own setting of one of
    :data:`USER_THREAD_VARIABLES` is kept and nothing is changed. Returns whether it pinned."""
    if not force and any(os.environ.get(v) for v in USER_THREAD_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    one_blas_thread()  # not entered as a context: the limit stays
    return True
