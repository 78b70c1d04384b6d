"""The disjunctive QP: data, validation, evaluation, and the `.npz` file format.

    minimise    ½ xᵀPx + qᵀx + const
    subject to  lb ≤ x ≤ ub,
                l[r] ≤ A[r]·x ≤ u[r]                 for every row r in no group (always on),
                ∃ r ∈ G: l[r] ≤ A[r]·x ≤ u[r]         for every group G (a disjunction).

A row *holds* at x when l[r] ≤ A[r]·x ≤ u[r]. Infinite entries of l, u, lb, ub mean "no bound".
"""

from __future__ import annotations

import functools
import math
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from ._errors import BnBError
from ._group_view import GroupView
from .factors import PSD_RTOL as PSD_RTOL
from .factors import checked_hessian


def _vector(name: str, value, size: int, default: float | None = None) -> np.ndarray:
    if value is None:
        return np.full(size, default, dtype=np.float64)
    arr = np.array(value, dtype=np.float64).reshape(-1) if np.ndim(value) <= 1 else None
    if arr is None or arr.shape != (size,):
        raise BnBError(f"{name} must have shape ({size},), got shape {np.shape(value)}")
    if np.isnan(arr).any():
        raise BnBError(f"{name} contains NaN at index {int(np.flatnonzero(np.isnan(arr))[0])}")
    return arr


def _finite(name: str, arr: np.ndarray) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = np.unravel_index(int(np.flatnonzero(bad)[0]), arr.shape)
        raise BnBError(f"{name} must be finite, got {arr[idx]} at index {tuple(map(int, idx))}")


class Groups(NamedTuple):
    """Groups in compressed form: group g is ``rows[ptr[g]:ptr[g + 1]]``.

    Validated without a per-group loop, for callers (the planner) that build many groups of
    different sizes.

    Attributes:
        rows: (R,) int row indices into A.
        ptr: (n_groups + 1,) int offsets, ptr[0] = 0, ptr[-1] = R, strictly increasing (no empty
            group).
    """

    rows: np.ndarray
    ptr: np.ndarray


def _groups_csr(groups, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate `groups` and flatten it to CSR arrays (group_rows, group_ptr)."""
    if isinstance(groups, GroupView):  # another problem's groups
        groups = Groups(groups.rows, groups.ptr)
    if isinstance(groups, Groups):
        rows = np.asarray(groups.rows)
        ptr = np.asarray(groups.ptr)
        integer = rows.dtype.kind in "iu" and ptr.dtype.kind in "iu"
        if rows.ndim != 1 or ptr.ndim != 1 or ptr.size < 1 or not integer:
            raise BnBError("Groups(rows, ptr) needs 1-D integer arrays with ptr of size >= 1")
        if ptr[0] != 0 or ptr[-1] != rows.size or (ptr[1:] <= ptr[:-1]).any():
            raise BnBError(
                f"Groups.ptr must start at 0, end at len(rows) = {rows.size} and increase strictly "
                f"(no empty group), got {ptr.tolist()[:10]}..."
            )
        if rows.size and (rows.min() < 0 or rows.max() >= m):
            k = int(np.flatnonzero((rows < 0) | (rows >= m))[0])
            g = int(np.searchsorted(ptr, k, side="right") - 1)
            raise BnBError(
                f"group {g} holds row index {int(rows[k])}, out of range: A has {m} rows "
                f"(valid indices 0..{m - 1})"
            )
        return _check_disjoint(rows.astype(np.int64), ptr.astype(np.int64))
    if (
        isinstance(groups, np.ndarray)
        and groups.ndim == 2
        and groups.shape[1] > 0
        and np.issubdtype(groups.dtype, np.integer)
    ):
        # Equal-sized groups (the planner's (G, M) layout): validate without a Python loop.
        G, M = groups.shape
        group_rows = groups.astype(np.int64).ravel()
        out = (group_rows < 0) | (group_rows >= m)
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise BnBError(
                f"group {k // M} holds row index {int(group_rows[k])}, out of range: A has {m} rows "
                f"(valid indices 0..{m - 1})"
            )
        ptr = list(range(0, G * M + 1, M))
        return _check_disjoint(group_rows, ptr)
    if isinstance(groups, np.ndarray) and groups.ndim == 2:
        groups = list(groups)
    if not isinstance(groups, Sequence | np.ndarray):
        raise BnBError(f"groups must be a sequence of int arrays of row indices, got {type(groups)}")
    rows, ptr = [], [0]
    for g, grp in enumerate(groups):
        arr = np.asarray(grp)
        if arr.ndim != 1 or arr.size == 0:
            raise BnBError(f"group {g} must be a non-empty 1-D array of row indices, got {grp!r}")
        if not np.issubdtype(arr.dtype, np.integer):
            if not (np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr))):
                raise BnBError(f"group {g} must hold integer row indices, got {arr!r}")
        arr = arr.astype(np.int64)
        out = (arr < 0) | (arr >= m)
        if out.any():
            raise BnBError(
                f"group {g} holds row index {int(arr[out][0])}, out of range: A has {m} rows "
                f"(valid indices 0..{m - 1})"
            )
        rows.append(arr)
        ptr.append(ptr[-1] + arr.size)
    group_rows = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    return _check_disjoint(group_rows, ptr)


def _check_disjoint(group_rows: np.ndarray, ptr) -> tuple[np.ndarray, np.ndarray]:
    """(group_rows, ptr as int64) once no row is in two groups; ptr: list or int array."""
    ptr = np.asarray(ptr, dtype=np.int64)
    if group_rows.size < 2 or bool((group_rows[1:] > group_rows[:-1]).all()):  # increasing: disjoint
        return group_rows, ptr
    uniq, counts = np.unique(group_rows, return_counts=True)
    if (counts > 1).any():
        r = int(uniq[counts > 1][0])
        owners = [g for g in range(ptr.size - 1) if r in group_rows[ptr[g] : ptr[g + 1]]]
        raise BnBError(
            f"row {r} appears more than once in groups (groups {owners}): groups must be disjoint "
            "and hold each row once"
        )
    return group_rows, ptr


def row_ranges(A: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Interval arithmetic: the smallest and largest value of A[r]·x over the box lb ≤ x ≤ ub.

    A (m, n), lb, ub (n,) → amin, amax (m,); ±inf where the box is unbounded along A[r].
    """
    if np.isfinite(lb).all() and np.isfinite(ub).all():
        Ap, An = np.maximum(A, 0.0), np.minimum(A, 0.0)
        return Ap @ lb + An @ ub, Ap @ ub + An @ lb
    pos, neg = A > 0, A < 0
    with np.errstate(invalid="ignore"):
        amin = np.where(pos, A * lb, 0.0).sum(1) + np.where(neg, A * ub, 0.0).sum(1)
        amax = np.where(pos, A * ub, 0.0).sum(1) + np.where(neg, A * lb, 0.0).sum(1)
    return amin, amax


@dataclass(frozen=True, eq=False)
class DisjunctiveQP:
    """A convex QP with disjunctions "at least one row of this group holds" (see module docstring).

    Args:
        P: (n, n) symmetric positive semidefinite Hessian (within a relative 1e-9).
        q: (n,) linear cost.
        A: (m, n) constraint rows.
        l: (m,) lower row bounds, l ≤ u, −inf for "no bound".
        u: (m,) upper row bounds, +inf for "no bound".
        groups: sequence of n_groups non-empty int arrays of row indices into A, disjoint; or a
            (G, M) int array of equal-sized groups; or a `Groups` (CSR) tuple.
        lb: (n,) lower end of the variable box (default: unbounded).
        ub: (n,) upper end of the variable box (default: unbounded).
        const: constant added to the objective.

    After construction ``groups`` is a `bnb.GroupView` (a sequence of read-only row-index
    arrays, one per group). Attributes beyond the arguments: `group_rows` (flat row indices) and `group_ptr`
    (n_groups + 1 offsets), so group g is `group_rows[group_ptr[g]:group_ptr[g + 1]]`;
    `always_on` (sorted indices of rows in no group); `lambda_min` (smallest eigenvalue of P).
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    groups: Sequence[np.ndarray]
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    const: float = 0.0
    group_rows: np.ndarray = field(init=False, repr=False)
    group_ptr: np.ndarray = field(init=False, repr=False)
    always_on: np.ndarray = field(init=False, repr=False)
    lambda_min: float = field(init=False, repr=False)

    def __post_init__(self):
        P = np.ascontiguousarray(self.P, dtype=np.float64)
        if P.ndim != 2 or P.shape[0] != P.shape[1] or P.shape[0] == 0:
            raise BnBError(f"P must be a square (n, n) matrix with n ≥ 1, got shape {P.shape}")
        n = P.shape[0]
        P, eig = checked_hessian(P)
        q = _vector("q", self.q, n)
        _finite("q", q)
        A = np.array(self.A, dtype=np.float64)
        if A.ndim == 1 and A.size == 0:
            A = A.reshape(0, n)
        if A.ndim != 2 or A.shape[1] != n:
            raise BnBError(f"A must have shape (m, {n}) to match P, got shape {A.shape}")
        _finite("A", A)
        m = A.shape[0]
        l, u = _vector("l", self.l, m), _vector("u", self.u, m)
        lb, ub = _vector("lb", self.lb, n, -np.inf), _vector("ub", self.ub, n, np.inf)
        for lo, hi, name in ((l, u, "l > u"), (lb, ub, "lb > ub")):
            bad = lo > hi
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise BnBError(f"{name} at index {i}: {lo[i]} > {hi[i]}")
        const = float(self.const)
        if not np.isfinite(const):
            raise BnBError(f"const must be finite, got {const}")
        group_rows, group_ptr = _groups_csr(self.groups, m)
        in_group = np.zeros(m, bool)
        in_group[group_rows] = True
        for name, value in dict(
            P=P,
            q=q,
            A=A,
            l=l,
            u=u,
            lb=lb,
            ub=ub,
            const=const,
            group_rows=group_rows,
            group_ptr=group_ptr,
            always_on=np.flatnonzero(~in_group),
            lambda_min=max(0.0, float(eig[0])),
        ).items():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
            object.__setattr__(self, name, value)
        object.__setattr__(self, "groups", GroupView(group_rows, group_ptr))

    def with_vectors(self, *, q=None, l=None, u=None, lb=None, ub=None, const=None) -> DisjunctiveQP:
        """This problem with new vectors, sharing its checked P, A and groups.

        For a caller that solves a sequence of problems whose matrices do not change (an agent
        with no disjunction, step after step): P's eigenvalue check, A's finiteness check and
        the groups' validation are not redone.

        Args:
            q: (n,) new linear cost; l, u: (m,) new row bounds; lb, ub: (n,) new box; const: new
                constant. None keeps the current value. Each is checked as the constructor
                checks it (shape, NaN, finite q and const, l ≤ u, lb ≤ ub).

        Returns:
            A new `DisjunctiveQP` (this one is unchanged).

        Raises:
            BnBError: a new value fails its check.
        """
        n, m = self.n, self.m
        new = {
            "q": self.q if q is None else _vector("q", q, n),
            "l": self.l if l is None else _vector("l", l, m),
            "u": self.u if u is None else _vector("u", u, m),
            "lb": self.lb if lb is None else _vector("lb", lb, n),
            "ub": self.ub if ub is None else _vector("ub", ub, n),
        }
        if q is not None:
            _finite("q", new["q"])
        for lo, hi, name in (("l", "u", "l > u"), ("lb", "ub", "lb > ub")):
            bad = new[lo] > new[hi]
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise BnBError(f"{name} at index {i}: {new[lo][i]} > {new[hi][i]}")
        new["const"] = self.const if const is None else float(const)
        if not np.isfinite(new["const"]):
            raise BnBError(f"const must be finite, got {new['const']}")
        out = object.__new__(DisjunctiveQP)
        for f in fields(self):  # the checked fields; cached properties are not copied
            value = new.get(f.name, getattr(self, f.name))
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
            object.__setattr__(out, f.name, value)
        return out

    # -- sizes --------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of variables."""
        return self.P.shape[0]

    @property
    def m(self) -> int:
        """Number of rows of A."""
        return self.A.shape[0]

    @property
    def n_groups(self) -> int:
        """Number of disjunction groups."""
        return len(self.group_ptr) - 1

    @functools.cached_property
    def box_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """(amin, amax), each (m,) and read-only: `row_ranges` of A over the box, computed once
        (the presolve and the search both need them)."""
        out = row_ranges(self.A, self.lb, self.ub)
        for a in out:
            a.flags.writeable = False
        return out

    # -- evaluation ---------------------------------------------------------------------------
    def objective(self, x: np.ndarray) -> float:
        """½ xᵀPx + qᵀx + const at x (n,)."""
        return float(0.5 * x @ self.P @ x + self.q @ x + self.const)

    def row_violation(self, x: np.ndarray) -> np.ndarray:
        """(m,) amount by which each row misses its bounds at x: max(l − A x, A x − u, 0).

        A row whose value is NaN (x holds NaN) misses by ``inf``, and so does a row that holds
        nowhere (``l = +inf`` or ``u = -inf``).
        """
        with np.errstate(invalid="ignore"):
            a = self.A @ x
            v = np.maximum(np.maximum(self.l - a, a - self.u), 0.0)
        return np.where(np.isnan(v), np.inf, v)

    def violation(self, x: np.ndarray) -> float:
        """Largest violation at x (n,) of the box, the always-on rows and the groups.

        A group's violation is the smallest violation of its rows. A point holding NaN has
        violation ``inf``: it is never feasible, whatever comparison a caller makes.
        """
        x = np.asarray(x, dtype=np.float64)
        if np.isnan(x).any():
            return math.inf
        v = self.row_violation(x)
        parts = [np.maximum(np.maximum(self.lb - x, x - self.ub), 0.0), v[self.always_on]]
        if self.n_groups:
            parts.append(np.minimum.reduceat(v[self.group_rows], self.group_ptr[:-1]))
        return float(max(p.max(initial=0.0) for p in parts))

    def sides_at(self, x: np.ndarray) -> np.ndarray:
        """(n_groups,) position within each group of its least violated row at x (first on ties)."""
        v = self.row_violation(x)[self.group_rows]
        ptr = self.group_ptr
        return np.array(
            [int(np.argmin(v[a:b])) for a, b in zip(ptr[:-1], ptr[1:], strict=True)], dtype=np.int64
        )

    # -- files ----------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write an `.npz` with P, q, A, l, u, lb, ub, const, group_rows, group_ptr (CSR groups)."""
        np.savez(
            path,
            P=self.P,
            q=self.q,
            A=self.A,
            l=self.l,
            u=self.u,
            lb=self.lb,
            ub=self.ub,
            const=np.float64(self.const),
            group_rows=self.group_rows,
            group_ptr=self.group_ptr,
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> DisjunctiveQP:
        """Read a file written by `save` (or by anyone following its format).

        Arrays are read with ``allow_pickle=False``: a file never runs code when loaded.

        Raises:
            BnBError: the file is missing, not an ``.npz`` (random or truncated bytes), holds
                pickled objects, or misses arrays of the format.
        """
        try:
            return cls._load(path)
        except FileNotFoundError:
            raise BnBError(f"{path}: no such file") from None
        except BnBError:
            raise
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
            if "allow_pickle" in str(exc):
                raise BnBError(f"{path}: holds pickled objects, refused (allow_pickle=False)") from None
            raise BnBError(f"{path}: not a readable bnb problem file ({type(exc).__name__}: {exc})") from None

    @classmethod
    def _load(cls, path) -> DisjunctiveQP:
        with open(path, "rb") as fh:
            if not zipfile.is_zipfile(fh):
                raise BnBError(f"{path}: not an .npz archive (empty, truncated or another format)")
            fh.seek(0)
            f = np.load(fh, allow_pickle=False)
            with f:
                missing = {"P", "q", "A", "l", "u", "group_rows", "group_ptr"} - set(f.files)
                if missing:
                    raise BnBError(f"{path}: missing arrays {sorted(missing)}; it holds {f.files}")
                rows, ptr = f["group_rows"], f["group_ptr"]
                if (
                    ptr.ndim != 1
                    or ptr.size < 1
                    or ptr[0] != 0
                    or ptr[-1] != rows.size
                    or (np.diff(ptr) < 0).any()
                ):
                    raise BnBError(
                        f"{path}: group_ptr must rise from 0 to len(group_rows) = {rows.size}, got {ptr}"
                    )
                groups = [rows[a:b] for a, b in zip(ptr[:-1], ptr[1:], strict=True)]
                get = {k: f[k] for k in ("lb", "ub") if k in f.files}
                return cls(
                    f["P"],
                    f["q"],
                    f["A"],
                    f["l"],
                    f["u"],
                    groups,
                    get.get("lb"),
                    get.get("ub"),
                    float(f["const"]) if "const" in f.files else 0.0,
                )
