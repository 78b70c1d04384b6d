"""jvo: risk-bounded motion planning of stochastic multi-agent systems with velocity obstacles.

The library never changes JAX's global configuration at import; for solver-facing work enable
float64 in your entry point: ``jax.config.update("jax_enable_x64", True)`` (the CLI, the tests,
the bench scripts and the notebooks do).
"""

from importlib import metadata as _metadata

from . import fallback as fallback
from . import geometry as geometry
from . import limits as limits
from . import metrics as metrics
from . import models as models
from . import parallel as parallel
from . import prediction as prediction
from . import problem as problem
from . import protocols as protocols
from . import registry as registry
from . import risk as risk
from . import scenarios as scenarios
from . import step_one as step_one
from ._errors import DataFileError as DataFileError
from ._errors import JvoError as JvoError
from ._errors import ParamsError as ParamsError
from ._errors import ResourceError as ResourceError
from ._errors import ScenarioError as ScenarioError
from ._errors import SimulationError as SimulationError
from ._errors import StateError as StateError
from ._errors import StudyError as StudyError
from ._errors import StudyWarning as StudyWarning
from ._errors import WorkerError as WorkerError
from .params import Neighbours as Neighbours
from .params import Params as Params
from .params import SolverOptions as SolverOptions
from .planner import Planner as Planner
from .plans import Plan as Plan
from .plans import PlanStatus as PlanStatus
from .scenarios import Scenario as Scenario
from .simulate import Run as Run
from .simulate import simulate as simulate

try:
    __version__ = _metadata.version("jvo")
except _metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0+unknown"

__all__ = [
    "DataFileError",
    "JvoError",
    "Neighbours",
    "Params",
    "ParamsError",
    "Plan",
    "PlanStatus",
    "Planner",
    "ResourceError",
    "Run",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "SolverOptions",
    "StateError",
    "StudyError",
    "StudyWarning",
    "WorkerError",
    "fallback",
    "geometry",
    "limits",
    "metrics",
    "models",
    "parallel",
    "plot",
    "prediction",
    "problem",
    "registry",
    "risk",
    "scenarios",
    "simulate",
    "step_one",
]


def __getattr__(name):
    # `jvo.plot` imports matplotlib: load it on first use, not at `import jvo`.
    if name == "plot":
        import importlib

        return importlib.import_module(".plot", __name__)
    raise AttributeError(f"module 'jvo' has no attribute {name!r}")
