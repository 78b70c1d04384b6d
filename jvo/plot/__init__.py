"""Figures of a closed-loop run (matplotlib).

Every plotting function takes an ``ax`` (or ``axes``), creates one when it is None, and returns it.
Agent ``i`` has the same colour in every figure (`agent_colors`). `save_figures` writes the standard
set of PNGs of ``jvo run`` / ``jvo plot`` without touching pyplot's global state.

One concept per submodule: ``layers`` (colours, obstacles, discs), ``figures`` (one run's map,
profiles and solve times), ``interaction`` (`interaction_times`, `snapshots`), ``sweep`` (runs of a
swept parameter on one map) and ``compare`` (several planners side by side).
"""

from .compare import compare_profile as compare_profile
from .compare import compare_solve_times as compare_solve_times
from .compare import compare_trajectories as compare_trajectories
from .compare import save_comparison as save_comparison
from .figures import input_profile as input_profile
from .figures import save_figures as save_figures
from .figures import solve_times as solve_times
from .figures import trajectories as trajectories
from .figures import velocity_profile as velocity_profile
from .interaction import interaction_times as interaction_times
from .interaction import snapshots as snapshots
from .layers import agent_colors as agent_colors
from .layers import obstacles as obstacles
from .sweep import paths_by_parameter as paths_by_parameter
from .sweep import save_paths_by_parameter as save_paths_by_parameter

__all__ = [
    "agent_colors",
    "compare_profile",
    "compare_solve_times",
    "compare_trajectories",
    "input_profile",
    "interaction_times",
    "obstacles",
    "paths_by_parameter",
    "save_comparison",
    "save_figures",
    "save_paths_by_parameter",
    "snapshots",
    "solve_times",
    "trajectories",
    "velocity_profile",
]
