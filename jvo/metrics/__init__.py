"""SPEC §9 metrics of a closed-loop run: continuous-time safety, arrival, smoothness, compute.

Pure numpy functions of arrays, plus `summarize`, which turns a `jvo.simulate.Run` into the
JSON-able dict written as ``metrics.json`` by ``jvo run``, and `format_summary`, its CLI text.

Continuous check: between two samples every agent's centre moves on the straight segment joining
them, all agents over the same interval. Two agents collide when their centres come closer than
``r_i + r_j`` at any instant; an agent hits a convex polygon when the signed distance from its
centre's segment to the polygon (negative inside) falls below ``r_i``.

Besides the DESIGN.md keys, `summarize` reports ``max_first_step_slack`` (the largest slack of
an applied step, SPEC §6 "how close each soft step came"; ``max_slack`` is over all horizon
steps), ``obstacle_clearances`` (per obstacle, the
minimum over agents and continuous time of signed distance − r_i [m]) and ``path_length_m``
(per agent, the length of the sampled path [m]).

Deadlock (`deadlocks`): an agent is stuck over a window of ``window`` seconds when its net speed
(displacement over the window / its length) is below ``speed``, it stays farther than ``far``
from its goal, and its goal distance falls by less than ``progress``; `summarize` reports
``deadlocked_agents``, ``deadlock_time_s`` and ``n_deadlocked`` with the defaults.

One concept per submodule: ``continuous`` (exact minimum distances between samples),
``progress`` (arrival, deadlocks, path lengths), ``smoothness`` (jerk, total variation, velocity
commands) and ``summary`` (`summarize`, `format_summary`, the compute statistics).
"""

from .continuous import PairDistances as PairDistances
from .continuous import closest_approach as closest_approach
from .continuous import obstacle_clearance as obstacle_clearance
from .continuous import pairwise_min_distance as pairwise_min_distance
from .continuous import segment_polygon_clearance as segment_polygon_clearance
from .progress import GOAL_TOLERANCE as GOAL_TOLERANCE
from .progress import SETTLE_WINDOW as SETTLE_WINDOW
from .progress import Arrival as Arrival
from .progress import Deadlocks as Deadlocks
from .progress import arrival as arrival
from .progress import deadlocks as deadlocks
from .progress import path_length_ratio as path_length_ratio
from .progress import path_lengths as path_lengths
from .smoothness import command_inputs as command_inputs
from .smoothness import command_smoothness as command_smoothness
from .smoothness import mean_squared_jerk as mean_squared_jerk
from .smoothness import total_variation as total_variation
from .smoothness import track_commands as track_commands
from .summary import format_summary as format_summary
from .summary import summarize as summarize

__all__ = [
    "GOAL_TOLERANCE",
    "SETTLE_WINDOW",
    "Arrival",
    "Deadlocks",
    "PairDistances",
    "arrival",
    "closest_approach",
    "command_inputs",
    "command_smoothness",
    "deadlocks",
    "format_summary",
    "mean_squared_jerk",
    "obstacle_clearance",
    "path_length_ratio",
    "path_lengths",
    "pairwise_min_distance",
    "segment_polygon_clearance",
    "summarize",
    "total_variation",
    "track_commands",
]
