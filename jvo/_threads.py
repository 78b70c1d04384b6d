"""One BLAS thread around planning (the context manager lives in `bnb._threads`), and the
environment that spawned worker processes inherit."""

from __future__ import annotations

import contextlib
import os

from bnb._threads import single_threaded_blas

__all__ = ["environment", "single_threaded_blas"]


@contextlib.contextmanager
def environment(env: dict[str, str]):
    """Set ``env`` in ``os.environ`` for the block (``XLA_FLAGS`` appended to flags already set),
    then restore the old values: processes started inside inherit it. Yields the values set."""
    old = {k: os.environ.get(k) for k in env}
    new = dict(env)
    if "XLA_FLAGS" in new and old.get("XLA_FLAGS"):
        new["XLA_FLAGS"] = f"{old['XLA_FLAGS']} {new['XLA_FLAGS']}"
    os.environ.update(new)
    try:
        yield new
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
