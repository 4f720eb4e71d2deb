"""hipwear: lubricated wear of hip-replacement bearings.

Transient elastohydrodynamic lubrication of the ball-in-socket joint coupled with a
film-thickness-dependent Archard wear law (see DESIGN.md and the reference paper).
"""

from importlib.metadata import PackageNotFoundError, version

from ._blas import pin_one_thread as pin_one_blas_thread

try:
    __version__ = version("hipwear")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "pin_one_blas_thread"]
