"""Planner names → planners: one place the CLI, comparisons and studies build planners from.

Every planner has the interface `jvo.simulate` uses: ``name``, ``params`` (a `jvo.Params`),
``reset()`` and ``plan_all(states) -> list[Plan]``.
"""

from __future__ import annotations

from ._errors import ParamsError
from .params import Params
from .scenarios import Scenario

__all__ = ["PLANNER_NAMES", "make_planner"]

PLANNER_NAMES = ("ours", "paper", "vo", "pbmpc", "orca")
"""The planner names:

- ``ours``: `jvo.Planner` with the given params;
- ``paper``: the same with `Params.paper` semantics (the caller passes paper params);
- ``vo``, ``pbmpc``, ``orca``: the baselines of `jvo.baselines`.
"""


def make_planner(name: str, params: Params, scenario: Scenario, **options):
    """A planner called ``name`` for ``scenario`` with formulation ``params``.

    Args:
        name: one of `PLANNER_NAMES`.
        params: horizon, bounds, noise and risk parameters shared by every planner.
        scenario: the team (goals, radii, obstacles).
        **options: planner-specific keyword options (see each baseline).

    Raises:
        ParamsError: an unknown name.
    """
    if name in ("ours", "paper"):
        from .planner import Planner

        planner = Planner(params, scenario, **options)
        planner.name = name
        return planner
    if name not in PLANNER_NAMES:
        raise ParamsError(f"unknown planner {name!r}; choose one of {', '.join(PLANNER_NAMES)}.")
    from . import baselines

    return baselines.make(name, params, scenario, **options)
