"""Typed values of configuration fields: scalars checked against a range, matrices against a
shape, command-line text parsed by a field's type, and field values as hashables. The ranges
(``rules``: name -> (words for messages, test)) belong to the caller (`jvo._options.RULES`)."""

from __future__ import annotations

import dataclasses
import functools
import json
import numbers
import typing

import numpy as np

from ._errors import ParamsError
from .models import LinearModel


def positive(v) -> bool:
    """True for a positive finite number."""
    return bool(np.isfinite(v) and v > 0)


KIND_WORDS = {int: "an integer", float: "a number", bool: "True or False", str: "a string"}


@functools.cache
def scalar_fields(cls) -> dict[str, tuple[type, bool]]:
    """{name: (kind, optional)} of the fields of ``cls`` typed int, float, bool or str (or ``X | None``)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        args = typing.get_args(hints[f.name]) or (hints[f.name],)
        kinds = [a for a in args if a is not type(None)]
        if len(kinds) == 1 and kinds[0] in KIND_WORDS:
            out[f.name] = (kinds[0], len(kinds) < len(args))
    return out


def scalar(name: str, value, kind: type, optional: bool, rules: dict):
    """``value`` of scalar field ``name`` as a ``kind`` (int, float, bool, str).

    Booleans are not numbers here (``horizon = true`` is refused), integers given as floats must
    be whole (``20.0``), and strings are never converted.

    Args:
        name: the field's name (for the range and the message).
        value: the value given.
        kind: int, float, bool or str.
        optional: whether None is accepted.
        rules: ``{name: (words for messages, test)}``, the ranges (module docstring).

    Raises:
        ParamsError: the value is not a ``kind`` or is outside the range of ``rules[name]``.
    """
    if value is None and optional:
        return None
    words, test = rules.get(name, (KIND_WORDS[kind], lambda v: True))
    is_bool = isinstance(value, bool | np.bool_)
    if kind is bool:
        ok = is_bool
        value = bool(value) if ok else value
    elif kind is str:
        ok = isinstance(value, str) and test(value)
    else:
        ok = isinstance(value, numbers.Real) and not is_bool
        if ok and kind is int:
            ok = isinstance(value, numbers.Integral) or bool(np.isfinite(value) and float(value).is_integer())
            value = int(value) if ok else value
        elif ok:
            value = float(value)
        ok = ok and bool(test(value))
    if not ok:
        raise ParamsError(f"{name} must be {'None or ' if optional else ''}{words}, got {value!r}.")
    return value


def parse_text(name: str, text: str, kind, optional: bool, rules: dict):
    """A command-line string as a value of scalar field ``name`` (see `jvo.Params.parse_field`).

    Args:
        name: the field's name.
        text: the string given (``none`` or ``null`` is None for an optional field).
        kind: int, float, bool or str.
        optional: whether None is accepted.
        rules: the ranges, as for `scalar`.

    Raises:
        ParamsError: the text does not parse as a ``kind`` or is outside the range.
    """
    t = text.strip()
    if optional and t.lower() in ("none", "null"):
        return None
    if kind is bool:
        words = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
        if t.lower() not in words:
            raise ParamsError(f"{name} must be true or false, got {text!r}.")
        return words[t.lower()]
    if kind is str:
        return scalar(name, t, kind, optional, rules)
    try:
        number = int(t) if kind is int else float(t)
    except ValueError:
        words = rules.get(name, (KIND_WORDS[kind],))[0]
        raise ParamsError(f"{name} must be {'None or ' if optional else ''}{words}, got {text!r}.") from None
    return scalar(name, number, kind, optional, rules)


def parse_matrix_text(name: str, text: str) -> tuple:
    """A command-line JSON list as the value of matrix field ``name`` (see `jvo.Params.parse_field`).

    Args:
        name: the field's name (for the message).
        text: a diagonal ``[a, b, ...]`` or rows ``[[...], ...]`` in JSON.

    Returns:
        The list as nested tuples (hashable); the shape is checked by `matrix` when a `Params`
        is built.

    Raises:
        ParamsError: the text is not a non-empty JSON list of numbers.
    """
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = None
    if not isinstance(value, list) or not value:
        raise ParamsError(
            f"{name} must be a JSON list: a diagonal [a, b, ...] or a matrix [[...], ...], got {text!r}."
        )
    value = tuple(tuple(row) if isinstance(row, list) else row for row in value)
    flat = [x for row in value for x in (row if isinstance(row, tuple) else (row,))]
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in flat):
        raise ParamsError(f"{name} must hold numbers only, got {text!r}.")
    return value


def matrix(name, value, n):
    """``value`` as a read-only symmetric PSD (n, n) float64 matrix (a 1-D value is its diagonal).

    Args:
        name: the field's name (for the message).
        value: (n, n) or (n,) array-like.
        n: the size.

    Raises:
        ParamsError: wrong shape, non-finite, asymmetric or not positive semidefinite.
    """
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParamsError(
            f"{name} must be a ({n}, {n}) matrix or a diagonal of {n} numbers, got {value!r}."
        ) from None
    if m.ndim == 1:
        m = np.diag(m)
    if m.shape != (n, n):
        raise ParamsError(f"{name} must be ({n}, {n}) or a diagonal of length {n}, got {m.shape}.")
    if not np.all(np.isfinite(m)):
        raise ParamsError(f"{name} contains NaN or inf: {m}.")
    if not np.allclose(m, m.T, atol=1e-12):
        raise ParamsError(f"{name} must be symmetric, got {m}.")
    lo = np.linalg.eigvalsh(m).min()
    if lo < -1e-12:
        raise ParamsError(f"{name} must be positive semidefinite; its smallest eigenvalue is {lo:.3g}.")
    m.setflags(write=False)
    return m


def hashable(value):
    """A field value as a hashable: arrays (and a model's arrays) by shape, dtype and bytes."""
    if isinstance(value, np.ndarray):
        return ("array", value.shape, value.dtype.str, value.tobytes())
    if isinstance(value, LinearModel):
        return ("model", *(hashable(getattr(value, f.name)) for f in dataclasses.fields(value)))
    return value
