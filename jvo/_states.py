"""The check of observed team states that every planner makes before it plans."""

from __future__ import annotations

import numpy as np

from ._errors import StateError

__all__ = ["check_team_states"]


def check_team_states(states, n: int, nx: int = 4) -> np.ndarray:
    """``states`` (n, nx) as float64, checked: the team's shape and finite entries.

    Args:
        states: the observed team states, (n, nx) [m, m, m/s, m/s] for the double integrator.
        n: team size.
        nx: state dimension of the planner's model.

    Returns:
        (n, nx) float64 the states.

    Raises:
        StateError: naming the shape received, or the (agent, component) entries that are NaN
            or inf.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.shape != (n, nx):
        raise StateError(f"states must have shape (n, nx) = ({n}, {nx}), got {states.shape}.")
    if not np.all(np.isfinite(states)):
        bad = np.argwhere(~np.isfinite(states))
        raise StateError(
            f"states contain NaN or inf at (agent, component) {bad[:5].tolist()}; "
            "planners do not plan from non-finite states."
        )
    return states
