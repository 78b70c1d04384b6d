"""One BLAS thread for small dense linear algebra (bnb's solves, the jvo planner).

The matrices are small (tens to a few hundred rows). Multi-threaded OpenBLAS gains
nothing on them, and on a loaded machine its threads wait for each other: a 176 × 176
``np.linalg.solve`` took 144 ms with the default threads against 0.33 ms with one, with the 2-core
box at load 6. `single_threaded_blas` limits BLAS to one thread for the duration of a block.
It uses threadpoolctl and restores the previous limit on exit. JAX's own thread pool is not
affected. Nested blocks on one thread cost nothing: only the outermost one sets and restores the
limit, and only for the libraries not on one thread already (through threadpoolctl's controllers, a
few µs a block).
"""

from __future__ import annotations

import contextlib
import functools
import threading

__all__ = ["single_threaded_blas"]


@functools.cache
def _blas():
    """threadpoolctl's controllers of the BLAS libraries loaded when first asked (a tuple)."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - a dependency; degrade to a no-op without it
        return ()
    return tuple(c for c in ThreadpoolController().lib_controllers if c.user_api == "blas")


_depth = threading.local()


@contextlib.contextmanager
def single_threaded_blas():
    """Context manager: BLAS libraries run on one thread inside the block."""
    depth = getattr(_depth, "value", 0)
    if depth:  # an enclosing block holds the limit
        yield
        return
    libs = _blas()
    # set (and afterwards restore) only the libraries not already on one thread
    previous = [(lib, n) for lib in libs if (n := lib.num_threads) != 1]
    _depth.value = 1
    try:
        for lib, _ in previous:
            lib.set_num_threads(1)
        yield
    finally:
        for lib, n in previous:
            lib.set_num_threads(n)
        _depth.value = 0
