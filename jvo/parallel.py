"""Agent solves of a control step on worker processes, with results identical to the serial path.

An agent's solve depends on the team arrays, its index and its own memory only (`jvo.planner.
AgentMemory`: its previous plan and sides). A `SolvePool` therefore cuts a step's agents into
chunks in a fixed order, sends each chunk with the team arrays and the chunk's memory to whichever
worker is free, and puts the returned memory back into the planner: the parent's `jvo.Planner`
stays the one owner of the state (``reset``, ``plan``, pickling work as in the serial path), and
which worker solved which chunk has no effect on any result.

Workers are ``spawn`` ed (the parent has initialised JAX, whose threads do not survive a fork),
with one BLAS/OpenMP thread each; they solve with numpy and `bnb` and never run JAX code. A
worker's copy of a planner is taken at the planner's first parallel step.

Bitwise equality with the serial path holds when no wall clock decides a solve: with
``Params.solver.time_budget`` and ``time_limit`` larger than any solve takes, node limits
(``solver.node_limit``, ``solver.fallback_node_limit``) are the only limits, and every field of a
`jvo.Run` but ``solve_time`` and ``info["wall_time_s"]`` is bitwise that of the serial run
(tested). Under a wall-clock budget (the default, 0.02 s) no two runs are bitwise equal, serial
ones included: where the budget cuts depends on the load. Statuses that a wall clock set say so
(``budget``, ``shifted``, ``fallback:limit``). One exception is known: ProxQP's solution can
differ in the last bit with where its input arrays sit in memory, so a run can then differ from
its serial twin even without a wall clock; the tests use seeds where it does not.
"""

from __future__ import annotations

import collections
import contextlib
import copy
import itertools
import multiprocessing
import numbers
import os
import traceback
import weakref
from collections.abc import Sequence
from multiprocessing.connection import wait

import numpy as np

from ._errors import ParamsError, WorkerError
from ._threads import environment

__all__ = ["SolvePool", "solve_pool"]

WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "JAX_PLATFORMS": "cpu",
}
"""Environment of the workers: one BLAS/OpenMP thread each (a solve is small dense algebra)."""

_KEEP_PLANNERS = 64
"""Planner copies a worker keeps (least recently used dropped first)."""


def _check_workers(workers) -> int:
    if isinstance(workers, bool | np.bool_) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ParamsError(
            f"workers must be an integer >= 1 (1: solve in this process), got {workers!r}; "
            f"this machine has {os.cpu_count()} cores."
        )
    return int(workers)


def _solver_copy(planner):
    """What a worker needs of ``planner``: a copy without JAX arrays or the roadmap (references are
    computed in the parent's team step)."""
    from .problem import QPMatrices

    c = copy.copy(planner)
    c.mats = QPMatrices(*(np.asarray(m) for m in planner.mats))
    c.roadmap = None
    return c


def _worker_main(conn) -> None:
    """A worker's loop: solve the chunks it is sent, reply with the plans and the memory."""
    from ._threads import single_threaded_blas

    solvers: dict[int, object] = {}
    teams: dict[int, tuple] = {}
    round_id = None
    with single_threaded_blas():
        while True:
            try:
                msg = conn.recv()
            except EOFError:  # the parent went away
                return
            if msg[0] == "close":
                return
            _, rnd, chunk, token, setup, forget, team, states, agents, share, memory, step, dump = msg
            try:
                for old in forget:
                    solvers.pop(old, None)
                if setup is not None:
                    solvers[token] = setup
                if rnd != round_id:
                    teams.clear()
                    round_id = rnd
                if team is not None:
                    teams[token] = (team, states)
                solver = solvers[token]
                team, states = teams[token]
                solver.dump_dir, solver.step = dump, step
                solver.restore(memory)
                plans = solver.solve_agents(team, states, agents, share)
                reply = ("ok", chunk, plans, solver.memory(agents))
            except Exception as exc:  # sent to the parent, which raises it
                reply = ("error", chunk, exc, traceback.format_exc())
            try:
                conn.send(reply)
            except Exception as exc:  # an exception that does not pickle
                conn.send(("error", chunk, None, f"{type(exc).__name__}: {exc}\n{reply[-1]}"))


def _shutdown(procs, conns) -> None:
    for conn in conns:
        with contextlib.suppress(OSError, ValueError):
            conn.send(("close",))
    for proc in procs:
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=5.0)
    for conn in conns:
        conn.close()


class SolvePool:
    """``workers`` processes that solve the agents of control steps, bitwise like the serial path.

    Use it as a context manager (or call `close`); `jvo.simulate` and `jvo.simulate.simulate_batch`
    take one as ``workers=`` (an int there makes a pool for the call). Start-up takes about a
    second per worker (spawn and imports), so share one pool over many runs.

    Args:
        workers: number of worker processes (>= 1); more than the machine's cores only adds load.
        chunks_per_worker: each step's agents are cut into about ``workers × chunks_per_worker``
            chunks handed out as workers come free (load balance against messages per step).

    Raises:
        ParamsError: ``workers`` or ``chunks_per_worker`` is not an integer >= 1.
    """

    def __init__(self, workers: int, *, chunks_per_worker: int = 2):
        self.workers = _check_workers(workers)
        if (
            isinstance(chunks_per_worker, bool | np.bool_)
            or not isinstance(chunks_per_worker, numbers.Integral)
            or chunks_per_worker < 1
        ):
            raise ParamsError(f"chunks_per_worker must be an integer >= 1, got {chunks_per_worker!r}.")
        self.chunks_per_worker = int(chunks_per_worker)
        ctx = multiprocessing.get_context("spawn")
        self._conns, self._procs = [], []
        with environment(WORKER_ENV):  # inherited by the spawned interpreters
            try:
                for _ in range(self.workers):
                    parent, child = ctx.Pipe()
                    proc = ctx.Process(target=_worker_main, args=(child,), daemon=True, name="jvo-solver")
                    proc.start()
                    child.close()
                    self._conns.append(parent)
                    self._procs.append(proc)
            except BaseException:
                _shutdown(self._procs, self._conns)
                raise
        self._finalizer = weakref.finalize(self, _shutdown, self._procs, self._conns)
        self._tokens: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._known = [collections.OrderedDict() for _ in range(self.workers)]
        self._counter = itertools.count()
        self._rounds = itertools.count()

    # ------------------------------------------------------------------ lifetime
    @property
    def closed(self) -> bool:
        """Whether the workers are stopped (after `close`)."""
        return not self._finalizer.alive

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        self._finalizer()

    def __enter__(self) -> SolvePool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __reduce__(self):
        raise TypeError("a SolvePool holds worker processes and cannot be pickled; make one per process.")

    def __repr__(self) -> str:
        return f"SolvePool(workers={self.workers}{', closed' if self.closed else ''})"

    # ------------------------------------------------------------------ solving
    def plan_team(self, planner, team, states, assembly_time: float = 0.0) -> list:
        """`jvo.Planner.plan_team` of ``planner`` with its agents solved on the workers (`plan_teams`).

        Args:
            planner: a `jvo.Planner`.
            team: its numpy `jvo.problem.TeamProblems` at ``states``.
            states: (n, 4) float64 observed team states [m, m, m/s, m/s].
            assembly_time: wall time [s] of the batched step, shared by the agents.
        """
        return self.plan_teams([planner], [team], [states], [assembly_time])[0]

    def plan_teams(
        self,
        planners: Sequence,
        teams: Sequence,
        states: Sequence,
        assembly_times: Sequence[float] | None = None,
    ) -> list[list]:
        """One control step of B planners (e.g. the runs of a lockstep batch) on the workers.

        Args:
            planners: B distinct `jvo.Planner` objects.
            teams: B numpy `jvo.problem.TeamProblems`, ``teams[b]`` of ``planners[b]`` at ``states[b]``.
            states: B (n_b, 4) float64 observed team states [m, m, m/s, m/s].
            assembly_times: B wall times [s] of the batched steps (default 0), shared by each
                run's agents as in `jvo.Planner.plan_team`.

        Returns:
            B lists of `jvo.Plan`, each bitwise ``planners[b].plan_team(teams[b], states[b])`` when
            no wall clock decides (module docstring); each planner's memory and ``step`` advance
            as there. When a solve raises, its exception is raised here (the worker's traceback
            as its cause) and no planner's memory changes.

        Raises:
            WorkerError: the pool is closed, a worker died, or an exception did not pickle.
        """
        from .planner import Planner

        if self.closed:
            raise WorkerError("this SolvePool is closed; make a new one.")
        B = len(planners)
        if assembly_times is None:
            assembly_times = [0.0] * B
        if not (len(teams) == len(states) == len(assembly_times) == B):
            raise ValueError(
                f"need one team, states and assembly time per planner; got {B} planners, {len(teams)} "
                f"teams, {len(states)} states and {len(assembly_times)} assembly times."
            )
        if len({id(p) for p in planners}) != B:
            raise ValueError("plan_teams needs distinct planner objects (each holds its run's memory).")
        for p in planners:
            if not isinstance(p, Planner):
                raise ParamsError(
                    f"a SolvePool solves jvo.Planner agents; got {type(p).__name__} (the baselines "
                    "plan in their own process: use workers=1)."
                )
        states = [p.check_states(x) for p, x in zip(planners, states, strict=True)]
        rnd = next(self._rounds)
        n_chunks = self.workers * self.chunks_per_worker
        total = sum(p.scenario.n_agents for p in planners)
        size = max(1, -(-total // n_chunks))
        tasks = []  # (b, agents)
        for b, p in enumerate(planners):
            n = p.scenario.n_agents
            tasks += [(b, np.arange(a, min(a + size, n))) for a in range(0, n, size)]
        tokens, setups = zip(*(self._token(p) for p in planners), strict=True)
        shares = [t / p.scenario.n_agents for p, t in zip(planners, assembly_times, strict=True)]
        has_team = [set() for _ in range(self.workers)]
        results: list = [None] * len(tasks)
        queue = collections.deque(range(len(tasks)))
        busy: dict[int, int] = {}  # worker → task
        failure = None
        while queue or busy:
            while queue and failure is None and len(busy) < self.workers:
                w = next(w for w in range(self.workers) if w not in busy)
                c = queue.popleft()
                b, agents = tasks[c]
                p, token = planners[b], tokens[b]
                setup, forget = self._introduce(w, token, setups[b])
                send_team = token not in has_team[w]
                has_team[w].add(token)
                msg = (
                    "solve",
                    rnd,
                    c,
                    token,
                    setup,
                    forget,
                    teams[b] if send_team else None,
                    states[b] if send_team else None,
                    agents,
                    shares[b],
                    p.memory(agents),
                    p.step,
                    p.dump_dir,
                )
                self._send(w, msg, agents, b)
                busy[w] = c
            if failure is not None:
                queue.clear()
            if not busy:
                break
            ready = wait([self._conns[w] for w in busy])
            for w in [w for w in busy if self._conns[w] in ready]:
                c = busy.pop(w)
                reply = self._recv(w, tasks[c])
                if reply[0] == "ok":
                    results[c] = reply
                elif failure is None:
                    failure = (w, c, reply)
        if failure is not None:
            self._raise(*failure, tasks)
        out: list[list] = [[] for _ in range(B)]
        for (b, _), (_, _, plans, memory) in zip(tasks, results, strict=True):
            out[b] += plans
            planners[b].restore(memory)
        for p in planners:
            p.step += 1
        return out

    def _token(self, planner) -> tuple:
        """(token, worker copy) of ``planner``; both are forgotten with the planner."""
        entry = self._tokens.get(planner)
        if entry is None:
            entry = self._tokens[planner] = (next(self._counter), _solver_copy(planner))
        return entry

    def _introduce(self, w: int, token: int, setup):
        """(the planner copy to send worker ``w`` or None when it has it, the tokens it may drop)."""
        known = self._known[w]
        if token in known:
            known.move_to_end(token)
            return None, []
        known[token] = None
        forget = []
        while len(known) > _KEEP_PLANNERS:
            forget.append(known.popitem(last=False)[0])
        return setup, forget

    def _send(self, w: int, msg, agents, b: int) -> None:
        try:
            self._conns[w].send(msg)
        except (OSError, EOFError) as exc:
            self._died(w, f"sending agents {agents.tolist()} of planner {b}", exc)

    def _recv(self, w: int, task):
        try:
            return self._conns[w].recv()
        except (OSError, EOFError) as exc:
            b, agents = task
            self._died(w, f"solving agents {agents.tolist()} of planner {b}", exc)

    def _died(self, w: int, doing: str, exc) -> None:
        proc = self._procs[w]
        proc.join(timeout=1.0)
        self.close()
        raise WorkerError(
            f"worker {w} (pid {proc.pid}) died while {doing} (exit code {proc.exitcode}; "
            f"{type(exc).__name__}); the pool is closed: make a new one."
        ) from None

    def _raise(self, w: int, c: int, reply, tasks) -> None:
        _, _, exc, text = reply
        b, agents = tasks[c]
        where = f"worker {w} failed solving agents {agents.tolist()} of planner {b}"
        remote = WorkerError(f"{where}; its traceback:\n{text}")
        if exc is None:
            raise remote
        raise exc from remote


@contextlib.contextmanager
def solve_pool(workers, planners: Sequence = ()):
    """Context manager: the pool that ``workers`` names for solving ``planners``' agents.

    ``workers`` is an int (1: None, solve in this process; k > 1: a new `SolvePool` of k
    processes, closed on exit) or a `SolvePool` (used as is and left open).

    Raises:
        ParamsError: ``workers`` is neither; or it asks for workers and a planner is not a
            `jvo.Planner` (checked before any process starts).
    """
    from .planner import Planner

    if isinstance(workers, SolvePool):
        k = workers.workers
    else:
        k = _check_workers(workers)
    if k > 1 or isinstance(workers, SolvePool):
        bad = sorted({type(p).__name__ for p in planners if not isinstance(p, Planner)})
        if bad:
            raise ParamsError(
                f"workers={workers!r} solves jvo.Planner agents in worker processes; got {', '.join(bad)} "
                "(the baselines plan in this process: use workers=1)."
            )
    if isinstance(workers, SolvePool):
        yield workers
    elif k == 1:
        yield None
    else:
        with SolvePool(k) as pool:
            yield pool
