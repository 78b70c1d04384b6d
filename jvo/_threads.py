"""One BLAS thread around planning; the context manager lives in `bnb._threads`."""

from bnb._threads import single_threaded_blas

__all__ = ["single_threaded_blas"]
