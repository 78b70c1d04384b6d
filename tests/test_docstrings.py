"""Every public function and class of `jvo` and `bnb` has a docstring (the documentation issue).

Public means: a function or class a module lists in ``__all__`` (a module without ``__all__``:
each name not starting with ``_`` that the module defines), plus the public methods and
properties those classes define themselves. A function with two or more plain parameters
(positional or positional-or-keyword, ``self`` and ``cls`` aside) names every one of them in its
docstring, so none is left undescribed.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import pkgutil
import re

import bnb
import jvo

PACKAGES = (jvo, bnb)

# Known gaps ("module:qualname" for a missing docstring, "module:qualname(param)" for an
# undescribed parameter). An entry that no longer fails is reported too, so the set only shrinks.
PENDING: set[str] = set()


def _modules():
    for package in PACKAGES:
        yield package
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if info.name.rsplit(".", 1)[-1] != "__main__":  # `python -m jvo.cli` runs the CLI
                yield importlib.import_module(info.name)


def _ours(obj) -> bool:
    return getattr(obj, "__module__", "").split(".")[0] in {p.__name__ for p in PACKAGES}


def _function(obj):
    """The plain function behind `obj` (through `jax.jit` and `functools` wrappers), else None."""
    obj = inspect.unwrap(obj) if callable(obj) and hasattr(obj, "__wrapped__") else obj
    return obj if inspect.isfunction(obj) else None


def _public_objects():
    """``{"module:qualname": object}`` of the public functions and classes, each once."""
    found = {}
    for module in _modules():
        if hasattr(module, "__all__"):
            names = list(module.__all__)
        else:
            names = [
                n
                for n, obj in vars(module).items()
                if not n.startswith("_") and getattr(obj, "__module__", None) == module.__name__
            ]
        for name in names:
            obj = getattr(module, name)
            target = obj if inspect.isclass(obj) else _function(obj)
            if target is not None and _ours(target):
                found.setdefault(f"{target.__module__}:{target.__qualname__}", target)
    return found


def _members(cls):
    """``(name, function, is_property)`` for the public methods and properties `cls` defines."""
    for name, attr in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(attr, property):
            yield name, attr.fget, True
        elif isinstance(attr, functools.cached_property):
            yield name, attr.func, True
        elif isinstance(attr, (staticmethod, classmethod)):
            yield name, attr.__func__, False
        elif _function(attr) is not None:
            yield name, _function(attr), False


def _class_doc(cls) -> str:
    doc = (vars(cls).get("__doc__") or "").strip()
    # dataclasses and named tuples without a docstring get their signature, "Name(a, b)", as one
    if re.fullmatch(rf"{re.escape(cls.__name__)}\(.*\)", doc, flags=re.S):
        return ""
    return doc


def _undescribed(function) -> list[str]:
    """The plain parameters of `function` its docstring does not name (none below two parameters)."""
    plain = [
        p.name
        for p in inspect.signature(function).parameters.values()
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.name not in ("self", "cls")
    ]
    if len(plain) < 2:
        return []
    doc = inspect.getdoc(function) or ""
    return [name for name in plain if not re.search(rf"(?<!\w){re.escape(name)}(?!\w)", doc)]


def _gaps() -> set[str]:
    gaps = set()
    for key, obj in _public_objects().items():
        if inspect.isclass(obj):
            if not _class_doc(obj):
                gaps.add(key)
            for name, function, is_property in _members(obj):
                member = f"{key}.{name}"
                if not (function.__doc__ or "").strip():
                    gaps.add(member)
                elif not is_property:
                    gaps.update(f"{member}({p})" for p in _undescribed(function))
        else:
            if not (obj.__doc__ or "").strip():
                gaps.add(key)
            else:
                gaps.update(f"{key}({p})" for p in _undescribed(obj))
    return gaps


def test_public_names_have_docstrings():
    gaps = _gaps()
    new = sorted(gaps - PENDING)
    fixed = sorted(PENDING - gaps)
    lines = []
    if new:
        lines.append(
            f"{len(new)} public names lack a docstring, or parameters their docstring does not name "
            "(add an Args: entry with shape and unit):"
        )
        lines += [f"  {g}" for g in new]
    if fixed:
        lines.append(f"{len(fixed)} PENDING entries are documented now; remove them from PENDING:")
        lines += [f"  {g}" for g in fixed]
    assert not lines, "\n".join(lines)


def test_the_walk_finds_the_api():
    found = _public_objects()
    for key in (
        "bnb.search:solve",
        "bnb.solution:Solution",
        "jvo.planner:Planner",
        "jvo.prediction:covariances",
    ):
        assert key in found, key
