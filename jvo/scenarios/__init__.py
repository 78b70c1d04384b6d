"""Scenarios: the agents' starts, goals and radii, and static polygon obstacles.

A scenario holds *what* the team must do; how it plans (horizon, risk bounds, ...) lives in
`jvo.Params`. The model and the built-in tasks are in `jvo.scenarios.model`; scenario files
(TOML) are read and written by `load` and `save` (`jvo.scenarios.files`).
"""

from .files import load as load
from .files import save as save
from .model import MAX_COORDINATE as MAX_COORDINATE
from .model import Scenario as Scenario
from .model import antipodal_circle as antipodal_circle
from .model import circle_task as circle_task
from .model import corridor as corridor
from .model import random_team as random_team

__all__ = [
    "MAX_COORDINATE",
    "Scenario",
    "antipodal_circle",
    "circle_task",
    "corridor",
    "load",
    "random_team",
    "save",
]
