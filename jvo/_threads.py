"""The runtime around planning: one BLAS thread (the context manager lives in `bnb._threads`),
no garbage-collector pauses inside the timed solves, and the environment that spawned worker
processes inherit."""

from __future__ import annotations

import contextlib
import gc
import os
import threading

from bnb._threads import single_threaded_blas

__all__ = ["deferred_gc", "environment", "single_threaded_blas"]

_gc_lock = threading.Lock()
_gc_holders = 0  # blocks open now
_gc_was_enabled = True  # the collector's state when the outermost block opened


@contextlib.contextmanager
def deferred_gc():
    """Context manager: Python's cyclic garbage collector does not run inside the block.

    A full (generation-2) collection walks every tracked object of the process (about 150,000
    once JAX, SciPy and a planner are loaded) and took up to 58 ms on this project's 2-core
    machine, which would land on whichever agent's solve was running: the one agent-step far
    over the real-time budget in a 16-agent map run. The planner's timed solves run inside this
    block; the collector is enabled again on exit (if it was enabled on entry), so a collection
    that fell due runs at the next allocation, between control steps. Reference counting still
    frees memory inside the block; only reference cycles wait. Nested and concurrent blocks are
    counted: the outermost exit restores.
    """
    global _gc_holders, _gc_was_enabled
    with _gc_lock:
        if _gc_holders == 0:
            _gc_was_enabled = gc.isenabled()
            gc.disable()
        _gc_holders += 1
    try:
        yield
    finally:
        with _gc_lock:
            _gc_holders -= 1
            if _gc_holders == 0 and _gc_was_enabled:
                gc.enable()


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
