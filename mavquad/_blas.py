"""One BLAS thread for the batched small-matrix work of the design and the checks.

SciPy's ``expm`` of a stack of 9x9 to 12x12 matrices calls its BLAS once per small product.
With OpenBLAS's default of one thread per core, every such call hands work to the other
threads and waits for them: on a 2-core machine that made a default design 3.4x slower in
wall time (37.3 s against 10.8 s, ``mavquad design``, load 2-3) for no parallel gain, the
threads only passing the work around. This module owns that limit; nothing else in
``mavquad`` changes the process's thread pools.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Any

__all__ = ["one_blas_thread"]

_controller: Any = None


def one_blas_thread() -> AbstractContextManager[Any]:
    """A context in which every loaded BLAS runs on one thread (restored on exit).

    Call it after the library doing the work (e.g. ``scipy.linalg``) is imported: the BLAS
    libraries are looked up once, on the first call.
    """
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    limit: AbstractContextManager[Any] = _controller.limit(limits=1, user_api="blas")
    return limit
