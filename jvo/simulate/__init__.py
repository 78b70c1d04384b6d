"""Closed-loop simulation: plan, apply ``u_0``, step the noisy plant, repeat.

The `Run` record holds everything a metric, a plot or a study needs, and saves to one ``.npz``.

The package: `record` (the `Run` and its file), `closed_loop` (`simulate`, `noise_samples`) and
`lockstep` (`simulate_batch`, `lockstep_teams`, `can_lockstep`).
"""

from .closed_loop import noise_samples as noise_samples
from .closed_loop import simulate as simulate
from .lockstep import can_lockstep as can_lockstep
from .lockstep import lockstep_teams as lockstep_teams
from .lockstep import simulate_batch as simulate_batch
from .record import Run as Run

__all__ = ["Run", "can_lockstep", "lockstep_teams", "noise_samples", "simulate", "simulate_batch"]
