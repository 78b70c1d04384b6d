"""ORCA (optimal reciprocal collision avoidance, RVO2) through the `pyrvo` package.

The collision-avoidance method people deploy: each agent takes the velocity nearest its preferred
one within the half-planes that share the avoidance effort equally with every neighbour over a
time horizon ``T`` (van den Berg et al., 2011). `pyrvo` wraps the RVO2 C++ library; RVO2 computes
all agents in one ``do_step``, so the per-agent time is that call's time over ``n`` (plus the
share of setting the states), in float32 as RVO2 does.

Same radii, speed bound and time step as the other planners: RVO2's speed bound is the disc
``‖v‖ ≤ max_speed`` (default ``v_max``, inside the MPC planners' per-axis box); the preferred
velocity points at the goal, ``(g − p)/tau`` capped at that disc. The command is realised as a
single integrator (see `jvo.baselines._common`). Static polygons go to RVO2's obstacle support
(``add_obstacle`` + ``process_obstacles``, counter-clockwise vertices as in `jvo.Scenario`).
"""

from __future__ import annotations

import time

import numpy as np

from .._errors import JvoError
from ..params import Params
from ..plans import Plan, PlanStats, PlanStatus
from ..scenarios import Scenario
from ._common import REALISATIONS, check_option, check_states, command_plan, preferred_velocities

__all__ = ["ORCAPlanner"]


def _import_pyrvo():
    try:
        import pyrvo
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise JvoError("the ORCA baseline needs the pyrvo package (RVO2): pip install 'jvo[orca]'") from exc
    return pyrvo


class ORCAPlanner:
    """ORCA/RVO2 velocity commands for every agent, one ``do_step`` per control step.

    Args:
        params: shared parameters (``tau``, ``v_max``, ``u_max``, ``horizon`` for the plan's
            length); the noise model is not used.
        scenario: goals, radii and obstacles.
        time_horizon: ORCA's time horizon T [s] against agents (default ``N·tau``, the MPC
            look-ahead).
        time_horizon_obst: ORCA's time horizon [s] against obstacles (default: ``time_horizon``).
        neighbor_dist: [m] RVO2's neighbour search radius (default: everyone within 100 m).
        max_neighbors: RVO2's neighbour count (default ``n − 1``).
        max_speed: [m/s] default ``v_max``.
        perturb: [m/s] symmetry breaking: a uniformly random vector of length ≤ ``perturb`` is
            added to each preferred velocity at every step (RVO2's examples do this; 0 = off).
        seed: seed of the perturbation (re-seeded by `reset`).
        realise: ``"instant"`` (default) or ``"clipped"`` (see `jvo.baselines._common`).
        inflation: [m] margin on ``r_i + r_j`` (each RVO2 disc gets ``r_i + inflation/2``);
            None (default) takes ``params.vo_inflation``, the margin the VO planners use against
            motion between samples (0.1 m in `jvo.Params()`, 0 in `jvo.Params.paper()`).
    """

    name = "orca"

    def __init__(
        self,
        params: Params,
        scenario: Scenario,
        *,
        time_horizon: float | None = None,
        time_horizon_obst: float | None = None,
        neighbor_dist: float = 100.0,
        max_neighbors: int | None = None,
        max_speed: float | None = None,
        perturb: float = 0.0,
        seed: int = 0,
        realise: str = "instant",
        inflation: float | None = None,
    ):
        check_option("realise", realise, REALISATIONS)
        self._pyrvo = _import_pyrvo()
        self.params, self.scenario = params, scenario
        n = scenario.n_agents
        self.time_horizon = float(time_horizon if time_horizon is not None else params.horizon * params.tau)
        self.time_horizon_obst = float(
            time_horizon_obst if time_horizon_obst is not None else self.time_horizon
        )
        self.neighbor_dist = float(neighbor_dist)
        self.max_neighbors = int(max_neighbors if max_neighbors is not None else max(n - 1, 1))
        self.max_speed = float(max_speed if max_speed is not None else params.v_max)
        if not (self.time_horizon > 0 and self.time_horizon_obst > 0 and self.max_speed > 0 and perturb >= 0):
            raise JvoError(
                f"ORCA needs time horizons > 0 s, max_speed > 0 m/s and perturb >= 0, got "
                f"{self.time_horizon}, {self.time_horizon_obst}, {self.max_speed}, {perturb}."
            )
        self.perturb, self.seed, self.realise = float(perturb), int(seed), realise
        self.inflation = float(params.vo_inflation if inflation is None else inflation)
        self.reset()

    def reset(self) -> None:
        """A fresh RVO2 simulator with the scenario's agents and obstacles; re-seed."""
        rvo = self._pyrvo
        sc = self.scenario
        sim = rvo.RVOSimulator()
        sim.set_time_step(float(self.params.tau))
        for i in range(sc.n_agents):
            sim.add_agent(
                tuple(map(float, sc.starts[i])),
                self.neighbor_dist,
                self.max_neighbors,
                self.time_horizon,
                self.time_horizon_obst,
                float(sc.radii[i] + 0.5 * self.inflation),
                self.max_speed,
                (0.0, 0.0),
            )
        for poly in sc.obstacles:
            sim.add_obstacle([tuple(map(float, v)) for v in poly])
        if sc.obstacles:
            sim.process_obstacles()
        self._sim = sim
        self._rng = np.random.default_rng(self.seed)

    def plan_all(self, states) -> list[Plan]:
        """One control step: RVO2's new velocity of every agent as its command [m/s].

        Args:
            states: (n, 4) float64 [m, m, m/s, m/s] observed team states.
        """
        p, sc, sim = self.params, self.scenario, self._sim
        n = sc.n_agents
        t0 = time.perf_counter()
        states = check_states(states, n)
        prefs = preferred_velocities(states[:, :2], sc.goals, self.max_speed, p.tau, "disc")
        if self.perturb > 0:
            ang = self._rng.uniform(0.0, 2.0 * np.pi, n)
            rad = self.perturb * self._rng.uniform(0.0, 1.0, n)
            prefs = prefs + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        for i in range(n):
            sim.set_agent_position(i, (float(states[i, 0]), float(states[i, 1])))
            sim.set_agent_velocity(i, (float(states[i, 2]), float(states[i, 3])))
            sim.set_agent_pref_velocity(i, (float(prefs[i, 0]), float(prefs[i, 1])))
        sim.do_step()
        commands = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(n)], dtype=np.float64)
        per_agent = (time.perf_counter() - t0) / n
        d = np.linalg.norm(states[:, None, :2] - states[None, :, :2], axis=-1)
        overlaps = (d < sc.radii[:, None] + sc.radii[None]).sum(axis=1) - 1
        plans = []
        for i in range(n):
            stats = PlanStats(
                time=per_agent,
                nodes=0,
                qp_solves=0,
                soft=False,
                max_slack=0.0,
                gap=0.0,
                n_neighbours=int(sim.get_agent_num_agent_neighbors(i)),
                n_groups=int(sim.get_agent_num_orca_lines(i)),
                overlaps=int(overlaps[i]),
            )
            objective = float(np.sum((commands[i] - prefs[i]) ** 2))
            plans.append(
                command_plan(
                    p,
                    states[i],
                    commands[i],
                    self.realise,
                    objective=objective,
                    status=PlanStatus.OPTIMAL,
                    stats=stats,
                )
            )
        return plans
