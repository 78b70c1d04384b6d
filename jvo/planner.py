"""The chance-constrained VO-MPC planner: one batched JAX step, then one B&B solve per agent.

``plan_all(states)`` is one control step of the whole team: `jvo.problem.team_problems` computes
every agent's QP data at once, a single hand-off brings it to numpy, and each agent's disjunctive
QP goes to `bnb.solve`, warm-started with the sides it chose at the previous step (shifted by one).
When an agent's hard problem has no solution within the budget, the prioritised fallback of
SPEC §6 plans (`jvo.fallback`).
"""

from __future__ import annotations

import logging
import numbers
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import bnb

from ._errors import ParamsError, StateError
from ._states import check_team_states
from ._threads import deferred_gc, single_threaded_blas
from .agent_problem import (
    AgentMemory,
    AgentProblem,
    AgentRows,
    assemble,
    brake_plan,
    stop_groups,
    to_numpy,
)
from .fallback import Level, assess, fallback, first_step_rows
from .guidance import Roadmap
from .limits import check_scenario
from .obstacles import pack
from .params import Params
from .plans import Ending, Plan, PlanStats, PlanStatus
from .problem import TeamProblems, qp_matrices, team_problems
from .scenarios import Scenario
from .step_one import feasible_point

__all__ = ["AgentMemory", "AgentProblem", "Planner", "to_numpy"]

log = logging.getLogger(__name__)

_CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
"""`SolverOptions.clock` names: the clock the budget's deadline is set on."""
FINISH_RESERVE = 0.1
"""The fraction of `SolverOptions.time_budget` (at most 2 ms) kept for what follows the last
search: the node or check that overruns its limit, and the plan's assessment."""


class Planner:
    """Risk-bounded VO-MPC planner for the agents of ``scenario``.

    Args:
        params: the formulation (`jvo.Params()` defaults, or `jvo.Params.paper()`).
        scenario: goals and radii of the team (starts are not used).
        deltas: optional (n,) per-agent VO risk bounds δ_i (default: the scenario's, else
            ``params.delta`` for all).
        epsilons: optional (n,) per-agent obstacle risk bounds ε_i (default: the scenario's, else
            ``params.epsilon``).
    """

    name = "ours"

    def __init__(
        self,
        params: Params,
        scenario: Scenario,
        deltas: Sequence[float] | None = None,
        epsilons: Sequence[float] | None = None,
    ):
        self.params = params
        self.scenario = scenario
        n = scenario.n_agents
        check_scenario(scenario, params, steps=1)  # refuse what cannot fit before building it
        for name, given, own, default in (
            ("deltas", deltas, scenario.deltas, params.delta),
            ("epsilons", epsilons, scenario.epsilons, params.epsilon),
        ):
            value = given if given is not None else own
            arr = np.full(n, default) if value is None else np.asarray(value, float)
            if arr.shape != (n,) or np.any((arr <= 0) | (arr >= 0.5)):
                raise StateError(f"{name} must be (n,) = ({n},) values in (0, 0.5), got {arr}.")
            setattr(self, name, arr)
        for name in ("v_max", "u_max"):
            own = getattr(scenario, name)
            setattr(self, name, np.full(n, getattr(params, name)) if own is None else np.asarray(own))
        self._obstacles = pack(scenario.obstacles)
        self.roadmap = (
            Roadmap(scenario.obstacles, scenario.radii, scenario.goals)
            if params.guide and scenario.obstacles
            else None
        )
        self.mats = qp_matrices(params)
        self._Su = np.asarray(self.mats.Su)
        self._Sx = np.asarray(self.mats.Sx)
        # The input box per agent and step, tightened by the feedback's spread (zero without).
        backoff = np.asarray(params.feedback_input_backoff).reshape(-1)  # shape: (nU,)
        empty = np.flatnonzero(self.u_max <= backoff.max(initial=0.0))
        if empty.size:
            raise ParamsError(
                f"feedback={params.feedback!r} tightens the input box by up to {backoff.max():.3g} "
                f"m/s², which empties the box of the agents {empty.tolist()} "
                f"(u_max {self.u_max.min():.3g} m/s²); raise their u_max or input_risk, or use feedback=None."
            )
        self._ub = self.u_max[:, None] - backoff[None]  # shape: (n, nU)
        self._lb = -self._ub
        LvSu = np.asarray(self.mats.LvSu)  # shape: (N, 2, nU)
        self._rows = AgentRows(
            H=np.asarray(self.mats.H),
            LvSu=LvSu,
            LpSu=np.asarray(self.mats.LpSu),
            vel_rows=LvSu.reshape(2 * params.horizon, -1),
            lb=self._lb,
            ub=self._ub,
            horizon=params.horizon,
            n_sides=params.n_sides,
        )
        self.dump_dir: Path | None = None  # when set, plan_all saves every problem (bnb npz)
        self.reset()

    def reset(self) -> None:
        """Forget the warm-start sides and plans (call between independent runs)."""
        n, N = self.scenario.n_agents, self.params.horizon
        self._prev_sides = np.full((n, n, N), -1, dtype=np.int64)
        self._prev_obs_sides = np.full((n, len(self.scenario.obstacles), N), -1, dtype=np.int64)
        self._prev_stop_sides = np.full((n, len(self.scenario.obstacles)), -1, dtype=np.int64)
        self._prev_U: list[np.ndarray | None] = [None] * n
        self.step = 0  # control steps planned since the reset (names the dumped problems)

    def memory(self, agents: Sequence[int]) -> AgentMemory:
        """A copy of the warm-start state of ``agents`` (see `AgentMemory`)."""
        a = np.asarray(agents, dtype=np.int64).reshape(-1)
        return AgentMemory(
            agents=a,
            sides=self._prev_sides[a].copy(),
            obs_sides=self._prev_obs_sides[a].copy(),
            stop_sides=self._prev_stop_sides[a].copy(),
            U=tuple(self._prev_U[i] for i in a),
        )

    def restore(self, memory: AgentMemory) -> None:
        """Set the warm-start state of ``memory.agents`` to ``memory`` (from `memory`)."""
        a = memory.agents
        self._prev_sides[a] = memory.sides
        self._prev_obs_sides[a] = memory.obs_sides
        self._prev_stop_sides[a] = memory.stop_sides
        for i, U in zip(a, memory.U, strict=True):
            self._prev_U[int(i)] = U

    # ----------------------------------------------------------------- assembly
    def check_states(self, states) -> np.ndarray:
        """``states`` (n, nx) float64 [m, m, m/s, m/s] checked: the team's shape, finite; a
        `StateError` names what is wrong."""
        return check_team_states(states, self.scenario.n_agents, self.params.model.nx)

    def references(self, states) -> np.ndarray:
        """(n, nx) reference states ``[p_ref, 0, 0]``: the goals, or in maps with ``params.guide``
        the point ``guide_lookahead`` metres ahead on each agent's roadmap path from ``states``."""
        if self.roadmap is None:
            return self.scenario.references
        points = self.roadmap.references(np.asarray(states)[:, :2], self.params.guide_lookahead)
        refs = np.zeros((self.scenario.n_agents, self.params.model.nx))
        refs[:, :2] = points
        return refs

    def team_inputs(self, states) -> dict:
        """The per-run keyword arguments of `jvo.problem.team_problems` besides ``states`` (n, nx):
        references, radii, risk bounds, speed and input bounds, packed polygons."""
        normals, offsets, valid = self._obstacles
        return dict(
            refs=self.references(states),
            radii=self.scenario.radii,
            deltas=self.deltas,
            epsilons=self.epsilons,
            v_max=self.v_max,
            u_max=self.u_max,
            obs_normals=normals,
            obs_offsets=offsets,
            obs_valid=valid,
        )

    def team(self, states) -> TeamProblems:
        """Every agent's QP data for team ``states`` (n, 4), as numpy arrays (one JAX call)."""
        states = self.check_states(states)
        out = team_problems(states, mats=self.mats, params=self.params, **self.team_inputs(states))
        return to_numpy(out)

    def agent_problem(self, team: TeamProblems, agent: int) -> AgentProblem:
        """Agent ``agent``'s disjunctive QP from the team arrays (numpy only, `assemble`)."""
        return assemble(team, agent, self._rows)

    def _warm_sides(self, agent: int, prob: AgentProblem) -> np.ndarray:
        """The previous step's sides shifted by one step (the last step repeats its predecessor's),
        as positions in this step's groups (−1 where the remembered row is not in the group)."""
        N = self.params.horizon
        G = prob.group_step.size
        if G == 0:  # nothing in range: no side to remember
            return np.full(0, -1, dtype=np.int64)
        shifted = np.minimum(prob.group_step + 1, N - 1)
        vo = prob.group_neighbour >= 0
        stop = stop_groups(prob)
        poly = ~vo & ~stop
        want = np.empty(G, dtype=np.int64)  # remembered row ids
        want[vo] = self._prev_sides[agent, prob.group_neighbour[vo], shifted[vo]]
        want[poly] = self._prev_obs_sides[agent, prob.group_obstacle[poly], shifted[poly]]
        want[stop] = self._prev_stop_sides[agent, prob.group_obstacle[stop]]
        warm = np.full(G, -1, dtype=np.int64)
        if G:
            owner = np.repeat(np.arange(G), np.diff(prob.group_ptr))
            hit = np.flatnonzero((prob.row_side == want[owner]) & (want[owner] >= 0))
            warm[owner[hit]] = hit - prob.group_ptr[owner[hit]]
        return warm

    def _remember(self, agent: int, prob: AgentProblem, sides: np.ndarray | None) -> None:
        self._prev_sides[agent].fill(-1)
        self._prev_obs_sides[agent].fill(-1)
        self._prev_stop_sides[agent].fill(-1)
        if sides is None or not sides.size:
            return
        ids = prob.row_side[prob.group_ptr[:-1] + sides]  # shape: (G,) row ids of the chosen sides
        vo = prob.group_neighbour >= 0
        stop = stop_groups(prob)
        poly = ~vo & ~stop
        self._prev_sides[agent, prob.group_neighbour[vo], prob.group_step[vo]] = ids[vo]
        self._prev_obs_sides[agent, prob.group_obstacle[poly], prob.group_step[poly]] = ids[poly]
        self._prev_stop_sides[agent, prob.group_obstacle[stop]] = ids[stop]

    def _shifted(self, agent: int) -> np.ndarray | None:
        """The previous plan shifted by one step (its last input repeated), or None."""
        prev = self._prev_U[agent]
        if prev is None:
            return None
        nu = self.params.model.nu
        return np.concatenate([prev[nu:], prev[-nu:]])

    def _solve(self, prob: AgentProblem, agent: int, t_assembly: float, x0: np.ndarray) -> Plan:
        """The real-time contract of SPEC §6 for one agent problem (see `SolverOptions.time_budget`)."""
        p, opt = self.params, self.params.solver
        nu = p.model.nu
        t0 = time.perf_counter()
        clock = _CLOCKS[opt.clock]
        reserve = min(FINISH_RESERVE * opt.time_budget, 0.002)
        left = opt.time_budget - t_assembly - reserve  # the budget counts the agent's assembly too
        deadline = clock() + max(left, 0.0)
        G = prob.group_step.size  # an agent with nothing in range (most agent-steps) has no group
        warm = self._warm_sides(agent, prob)
        shifted = self._shifted(agent)
        # The exact first-step check: when no u_0 satisfies the first step's hard rows, neither
        # does any plan, and the B&B is skipped (without a first-step group the search decides).
        first_ok = True
        if G and np.any(prob.group_step == 0):
            planar = first_step_rows(prob, nu)
            hints = np.zeros((1, nu)) if shifted is None else np.stack([shifted[:nu], np.zeros(nu)])
            first_ok = feasible_point(planar, hints=hints) is not None
        nodes = qp_solves = 0
        U = sides = report = None
        gap, warm_optimal = np.nan, None
        if first_ok:
            sol = bnb.solve(
                prob.qp,
                warm_sides=warm,
                node_limit=opt.node_limit,
                time_limit=min(opt.time_limit, max(0.5 * left, 1e-4)),
                incumbent_time_limit=opt.settle_share * opt.time_budget,
                priorities=prob.group_step if opt.branch_by_step else None,
                links=prob.links if opt.linked_dive else None,
                dive_qp_limit=opt.linked_dive,
                clock=clock,
            )
            nodes, qp_solves = sol.nodes, sol.qp_solves
            warm_optimal = getattr(sol.stats, "warm_sides_optimal", None)
            if sol.x is not None:
                U, sides, gap = sol.x, sol.sides, sol.gap
                ending = Ending.OPTIMAL if sol.status is bnb.Status.OPTIMAL else Ending.BUDGET
            elif sol.status is bnb.Status.INFEASIBLE:
                ending = Ending.INFEASIBLE
            else:
                ending = Ending.LIMIT
                if shifted is not None and assess(prob, shifted)[2] <= 1e-6:
                    U, ending = shifted, Ending.SHIFTED
                    sides = prob.qp.sides_at(U) if prob.group_step.size else np.zeros(0, np.int64)
        else:
            ending = Ending.STEP_ONE
        if U is None:
            fb = fallback(
                prob,
                nu,
                p.horizon,
                warm,
                deadline,
                opt.fallback_node_limit,
                brake=brake_plan(p.model, x0, self._lb[agent], self._ub[agent], p.horizon),
                branch_by_step=opt.branch_by_step,
                tight_first_feasible=first_ok,
                proved_infeasible=ending is not Ending.LIMIT,
                linked_dive=opt.linked_dive,
                clock=clock,
            )
            U, sides, report = fb.U, fb.sides, fb.report
            nodes, qp_solves = nodes + fb.nodes, qp_solves + fb.qp_solves
        level, max_slack, first_slack = assess(prob, U)
        level = Level.OPTIMAL if ending is Ending.OPTIMAL else level
        self._remember(agent, prob, sides)
        self._prev_U[agent] = U
        qp = prob.qp
        objective = float(0.5 * U @ qp.P @ U + qp.q @ U + qp.const)
        x = self._Sx @ x0 + self._Su @ U  # shape: (N, nx)
        soft = report is not None
        stats = PlanStats(
            time=time.perf_counter() - t0 + t_assembly,
            nodes=int(nodes),
            qp_solves=int(qp_solves),
            soft=soft,
            max_slack=float(max_slack),
            gap=float(gap),
            n_neighbours=int(np.unique(prob.group_neighbour[prob.group_neighbour >= 0]).size) if G else 0,
            n_groups=int(prob.group_step.size),
            overlaps=prob.overlaps,
            warm_optimal=warm_optimal if not soft else None,
            first_slack=float(first_slack),
            level=int(level),
            ending=ending,
            fallback=report,
        )
        if soft:
            status = PlanStatus.fallback(ending, penetration=level <= Level.POLYGONS)
        else:
            status = PlanStatus(ending.name.lower())
        return Plan(
            u=U.reshape(p.horizon, nu), x=x, objective=objective, status=status, stats=stats, sides=sides
        )

    def plan(self, states, agent: int) -> Plan:
        """Plan for one agent from team ``states`` (n, 4) float64 [m, m, m/s, m/s]."""
        n = self.scenario.n_agents
        if (
            isinstance(agent, bool | np.bool_)
            or not isinstance(agent, numbers.Integral)
            or not 0 <= agent < n
        ):
            raise StateError(f"agent must be an integer in [0, {n}), got {agent!r}.")
        t0 = time.perf_counter()
        team = self.team(states)
        x0 = np.asarray(states, dtype=np.float64)[int(agent)]
        with single_threaded_blas(), deferred_gc():
            prob = self.agent_problem(team, int(agent))
            return self._solve(prob, int(agent), time.perf_counter() - t0, x0)

    def plan_all(self, states) -> list[Plan]:
        """One control step of the whole team: a plan per agent (the batched step runs once).

        Args:
            states: (n, 4) float64 [m, m, m/s, m/s] observed team states.

        Returns:
            n `Plan` objects, in agent order.
        """
        t0 = time.perf_counter()
        team = self.team(states)
        return self.plan_team(team, states, assembly_time=time.perf_counter() - t0)

    def plan_team(self, team: TeamProblems, states, assembly_time: float = 0.0) -> list[Plan]:
        """One control step from team arrays already computed (e.g. by `jvo.simulate.lockstep_teams`).

        Args:
            team: numpy `TeamProblems` of this planner's team at ``states`` (no batch axes).
            states: (n, 4) float64 observed team states the arrays were computed from.
            assembly_time: wall time [s] of the batched step, shared equally by the agents.
        """
        states = self.check_states(states)
        n = self.scenario.n_agents
        plans = self.solve_agents(team, states, range(n), assembly_time / n)
        self.step += 1
        return plans

    def solve_agents(
        self, team: TeamProblems, states, agents: Sequence[int], assembly_share=0.0
    ) -> list[Plan]:
        """The plans of ``agents`` at this control step, in that order (numpy and bnb only).

        Each agent's solve reads and updates its own memory (`AgentMemory`) only, so the agents of
        a step may be solved in any grouping (`jvo.parallel.SolvePool`); ``plan_team`` solves all.

        Args:
            team: numpy `TeamProblems` of this planner's team at ``states`` (no batch axes).
            states: (n, 4) float64 checked team states (`check_states`).
            agents: the agent indices to solve.
            assembly_share: [s] each agent's share of the batched step's time.
        """
        plans = []
        with single_threaded_blas(), deferred_gc():
            for i in agents:
                t1 = time.perf_counter()
                prob = self.agent_problem(team, i)
                if self.dump_dir is not None:
                    self.dump_dir.mkdir(parents=True, exist_ok=True)
                    prob.qp.save(self.dump_dir / f"t{self.step:05d}_a{i:03d}.npz")
                plans.append(self._solve(prob, i, assembly_share + time.perf_counter() - t1, states[i]))
        return plans
