"""One BLAS thread for small dense linear algebra (bnb's solves, the jvo planner).

The matrices are small (tens to a few hundred rows). Multi-threaded OpenBLAS gains
nothing on them, and on a loaded machine its threads wait for each other: a 176 × 176
``np.linalg.solve`` took 144 ms with the default threads against 0.33 ms with one, with the 2-core
box at load 6. `single_threaded_blas` limits BLAS to one thread for the duration of a block.
It uses threadpoolctl and restores the previous limit on exit. JAX's own thread pool is not
affected. Nested blocks on one thread cost nothing: only the outermost one sets and restores the
limit (threadpoolctl's calls take about 35 µs a block, a tenth of an easy solve).
"""

from __future__ import annotations

import contextlib
import functools
import threading

__all__ = ["single_threaded_blas"]


@functools.cache
def _controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - a dependency; degrade to a no-op without it
        return None
    return ThreadpoolController()


_depth = threading.local()


@contextlib.contextmanager
def single_threaded_blas():
    """Context manager: BLAS libraries run on one thread inside the block."""
    ctl = _controller()
    depth = getattr(_depth, "value", 0)
    if ctl is None or depth:  # no threadpoolctl, or an enclosing block holds the limit
        yield
        return
    _depth.value = 1
    try:
        with ctl.limit(limits=1, user_api="blas"):
            yield
    finally:
        _depth.value = 0
