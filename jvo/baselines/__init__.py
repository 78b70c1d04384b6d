"""The baselines of the paper's comparisons, with the interface of `jvo.Planner`.

- `VOPlanner`: pure velocity obstacle (single integrator, exact 2-D disjunctive QP by `bnb`);
- `PBMPCPlanner`: position-based MPC (linearised ``‖p_i − p_j‖ ≥ d_safe``, a convex QP per agent);
- `ORCAPlanner`: ORCA / RVO2 through `pyrvo` (optional extra: ``pip install 'jvo[orca]'``).

Every planner has ``name``, ``params``, ``reset()`` and ``plan_all(states) -> list[jvo.Plan]``, so
`jvo.simulate`, `jvo.metrics` and `jvo.plot` take any of them; `make` builds one by name, and
`compare` runs several on the same scenario and seeds (``jvo compare``).
"""

from __future__ import annotations

from .._errors import ParamsError
from ..params import Params
from ..scenarios import Scenario
from ._common import preferred_velocities as preferred_velocities
from .comparison import Comparison as Comparison
from .comparison import compare as compare
from .comparison import table_markdown as table_markdown
from .orca import ORCAPlanner as ORCAPlanner
from .pbmpc import PBMPCPlanner as PBMPCPlanner
from .vo import VOPlanner as VOPlanner

__all__ = [
    "BASELINES",
    "Comparison",
    "ORCAPlanner",
    "PBMPCPlanner",
    "VOPlanner",
    "compare",
    "make",
    "preferred_velocities",
    "table_markdown",
]

BASELINES = {"vo": VOPlanner, "pbmpc": PBMPCPlanner, "orca": ORCAPlanner}
"""Baseline planner classes by registry name (see `jvo.registry.PLANNER_NAMES`)."""


def make(name: str, params: Params, scenario: Scenario, **options):
    """The baseline called ``name`` with keyword options.

    Args:
        name: ``"vo"``, ``"pbmpc"`` or ``"orca"`` (the keys of `BASELINES`).
        params: the planning parameters.
        scenario: the scenario it plans for.
        **options: the baseline class's own keyword options.

    Raises:
        ParamsError: an unknown name.
    """
    try:
        cls = BASELINES[name]
    except KeyError:
        raise ParamsError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}.") from None
    return cls(params, scenario, **options)
