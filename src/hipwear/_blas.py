"""One BLAS thread for the code that needs it (``threadpoolctl``).

A ``ThreadpoolController`` is made once, on first use (numpy's BLAS is loaded by then), so
entering the context costs ≈ 0.04 ms instead of ≈ 0.5 ms for ``threadpool_limits``.
"""

from __future__ import annotations

_CONTROLLER = None


def one_blas_thread():
    """A context in which the loaded BLAS libraries use one thread."""
    global _CONTROLLER
    if _CONTROLLER is None:
        import threadpoolctl

        _CONTROLLER = threadpoolctl.ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")
