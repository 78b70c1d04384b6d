"""Recording the problems handed to `bnb.solve`, to replay them later (benchmarks, tests).

>>> with bnb.record("dumps/door", max_problems=200):
...     run_the_planner()                 # every bnb.solve call saves its problem

or, without touching the caller, ``BNB_DUMP_DIR=dumps/door python ...`` (``BNB_DUMP_MAX`` caps
the count). A recorded call writes ``DIR/NNNNNN.npz`` with `DisjunctiveQP.save` and
``DIR/NNNNNN.options.npz`` with the options that shape the search: ``warm_sides`` (n_groups,)
and ``priorities`` (n_groups,) int (absent when not given), ``node_limit``, ``time_limit`` [s],
``first_feasible`` (bool), ``incumbent_node_limit`` (-1 for None) and, when given, the
`bnb.Links` as ``links_class`` (n_groups,) and ``links_label`` (R,) int. NNNNNN is the call's index
in the recording, counted on from the highest number already in DIR, so several recordings can
share a folder. Saving happens before the solve and is not part of its time.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._errors import BnBError
from .dive import Links
from .problem import DisjunctiveQP

logger = logging.getLogger(__name__)

ENV_DIR = "BNB_DUMP_DIR"
ENV_MAX = "BNB_DUMP_MAX"
_NAME = re.compile(r"^(\d{6})\.npz$")


@dataclass
class Recorder:
    """Where and how many problems to save (the arguments of `bnb.record`).

    Attributes:
        directory: the folder the files go to.
        max_problems: the cap on files kept (inf: none).
        every: save one call in `every`.
        spread: thin the kept files and double `every` when the cap is reached.
        seen: calls offered so far.
        saved: files kept so far.
        next_id: the first free file id in the folder when the recording began; a call's file id
            is `next_id` plus its index among the calls.
        kept: the ids of the files kept.
    """

    directory: Path
    max_problems: float = math.inf
    every: int = 1
    spread: bool = False
    seen: int = 0
    saved: int = 0
    next_id: int = 0
    kept: list = field(default_factory=list)

    def offer(self, prob: DisjunctiveQP, options: dict) -> Path | None:
        """Save `prob` and its `options` if the stride and the cap allow.

        Args:
            prob: the problem given to `bnb.solve`.
            options: its keyword arguments that shape the search (module docstring).

        Returns:
            The path of the saved problem, or None when this call is not saved.
        """
        self.seen += 1
        if (self.seen - 1) % self.every:
            return None
        if self.saved >= self.max_problems:
            if not self.spread or self.max_problems < 1:
                return None
            self._thin()
            if (self.seen - 1) % self.every:
                return None
        file_id = self.next_id + self.seen - 1
        path = self.directory / f"{file_id:06d}.npz"
        prob.save(path)
        arrays = {}
        for key, value in options.items():
            if key == "links":
                if value is not None:
                    arrays["links_class"] = np.asarray(value.group_class)
                    arrays["links_label"] = np.asarray(value.row_label)
                continue
            if value is None:
                if key == "incumbent_node_limit":
                    arrays[key] = np.int64(-1)
                continue
            arrays[key] = np.asarray(value)
        np.savez(self.directory / f"{file_id:06d}.options.npz", **arrays)
        self.kept.append(file_id)
        self.saved += 1
        return path

    def _thin(self) -> None:
        """Delete every other kept file and double the stride (keeps the sample evenly spread)."""
        drop, self.kept = self.kept[1::2], self.kept[0::2]
        for i in drop:
            for suffix in (".npz", ".options.npz"):
                (self.directory / f"{i:06d}{suffix}").unlink(missing_ok=True)
        self.saved = len(self.kept)
        self.every *= 2


_active: list[Recorder] = []


def _first_free(directory: Path) -> int:
    ids = [int(m.group(1)) for p in directory.iterdir() if (m := _NAME.match(p.name))]
    return max(ids, default=-1) + 1


@contextlib.contextmanager
def record(
    directory: str | os.PathLike, max_problems: int | None = None, every: int = 1, *, spread: bool = False
) -> Iterator[Recorder]:
    """Save every problem given to `bnb.solve` inside the block (see module docstring).

    Args:
        directory: folder to write into (created if missing).
        max_problems: stop saving after this many (None: no cap).
        every: save one call in `every` (1: all), counting from the first call in the block.
        spread: when the cap is reached, delete every other saved file and double `every`, so
            the files left (between max_problems / 2 and max_problems) are spread evenly over
            all the calls of the block instead of being its first ones.

    Yields:
        the `Recorder` (``saved`` is how many files it wrote). Recordings nest: the innermost
        one receives the problems.
    """
    if max_problems is not None and not (isinstance(max_problems, int) and max_problems >= 0):
        raise BnBError(f"max_problems must be an int >= 0 or None, got {max_problems!r}")
    if not (isinstance(every, int) and every >= 1):
        raise BnBError(f"every must be an int >= 1, got {every!r}")
    path = Path(directory)
    path.mkdir(parents=True, exist_ok=True)
    cap = math.inf if max_problems is None else max_problems
    rec = Recorder(path, cap, every, spread, next_id=_first_free(path))
    _active.append(rec)
    try:
        yield rec
    finally:
        _active.remove(rec)


_env_recorder: Recorder | None = None


def _from_env() -> Recorder | None:
    global _env_recorder
    directory = os.environ.get(ENV_DIR)
    if not directory:
        return None
    if _env_recorder is None or _env_recorder.directory != Path(directory):
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        cap = os.environ.get(ENV_MAX)
        try:
            limit = math.inf if not cap else int(cap)
        except ValueError:
            raise BnBError(f"{ENV_MAX} must be an int, got {cap!r}") from None
        _env_recorder = Recorder(path, limit, next_id=_first_free(path))
    return _env_recorder


def offer(prob: DisjunctiveQP, options: dict) -> None:
    """Called by `bnb.solve`: hand the problem to the active recording, if there is one.

    Args:
        prob: the problem given to `bnb.solve`.
        options: its keyword arguments that shape the search (`Recorder.offer`).
    """
    rec = _active[-1] if _active else _from_env()
    if rec is not None and isinstance(prob, DisjunctiveQP):
        path = rec.offer(prob, options)
        if path is not None:
            logger.debug("recorded %s", path)


def load_options(path: str | os.PathLike) -> dict:
    """The options saved next to a recorded problem ``DIR/NNNNNN.npz`` ({} when there are none).

    Args:
        path: the recorded problem's file.

    Returns:
        `bnb.solve` keyword arguments, those that were recorded:

            - ``warm_sides``: (n_groups,) int64;
            - ``priorities``: (n_groups,) int64;
            - ``node_limit``: int;
            - ``time_limit``: float [s];
            - ``first_feasible``: bool;
            - ``incumbent_node_limit``: int or None;
            - ``links``: `bnb.Links`.
    """
    p = Path(path)
    side = p.with_name(p.stem + ".options.npz")
    if not side.exists():
        return {}
    out = {}
    with np.load(side, allow_pickle=False) as f:
        for key in f.files:
            value = f[key]
            if key in ("warm_sides", "priorities"):
                out[key] = value.astype(np.int64)
            elif key == "incumbent_node_limit":
                out[key] = None if int(value) < 0 else int(value)
            elif key == "first_feasible":
                out[key] = bool(value)
            elif key == "node_limit":
                out[key] = int(value)
            elif key == "time_limit":
                out[key] = float(value)
        if "links_class" in f.files and "links_label" in f.files:
            out["links"] = Links(f["links_class"].astype(np.int64), f["links_label"].astype(np.int64))
    return out
