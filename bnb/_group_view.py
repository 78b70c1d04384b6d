"""`GroupView`: a problem's groups as a read-only sequence of row-index arrays, made on demand."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["GroupView"]


class GroupView(Sequence):
    """The groups of a `bnb.DisjunctiveQP` as a sequence: item g is the (read-only) int64 array
    ``rows[ptr[g]:ptr[g + 1]]`` of group g's row indices.

    A view over the problem's CSR arrays: nothing is split until an item is asked for (a planner
    builds thousands of problems with tens of groups each, and reads them through the CSR
    arrays; splitting every one into arrays cost about a third of a problem's construction).

    Args:
        rows: (R,) int64 flat row indices, read-only.
        ptr: (G + 1,) int64 offsets.
    """

    __slots__ = ("_ptr", "_rows")

    def __init__(self, rows: np.ndarray, ptr: np.ndarray):
        self._rows, self._ptr = rows, ptr

    @property
    def rows(self) -> np.ndarray:
        """(R,) int64 the flat row indices (the problem's ``group_rows``)."""
        return self._rows

    @property
    def ptr(self) -> np.ndarray:
        """(G + 1,) int64 the offsets (the problem's ``group_ptr``)."""
        return self._ptr

    def __len__(self) -> int:
        return len(self._ptr) - 1

    def __getitem__(self, g):
        if isinstance(g, slice):
            return tuple(self[i] for i in range(*g.indices(len(self))))
        n = len(self)
        g = int(g)
        if not -n <= g < n:
            raise IndexError(f"group index {g} out of range for {n} groups")
        g %= n
        return self._rows[self._ptr[g] : self._ptr[g + 1]]

    def __eq__(self, other) -> bool:
        if not isinstance(other, Sequence):
            return NotImplemented
        return len(other) == len(self) and all(map(np.array_equal, self, other))

    __hash__ = None

    def __repr__(self) -> str:
        return repr(tuple(self))
