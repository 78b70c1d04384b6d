"""The branch-and-bound: nodes, branching, pruning, incumbent, limits and statistics.

A node fixes one row for some groups (and excludes the rows tried before it in those groups, see
`bnb.tree`). Its relaxation enforces the always-on rows and the fixed rows and relaxes the rows of
free groups to loose finite bounds (the box's range of A_r x, padded), which the box implies, so
the relaxation is solved over the other rows only. It is solved exactly by the dual active-set
method of `bnb.dual_active_set` (P ≻ 0), resumed from the parent's active set, which also proves
infeasible children by a Farkas ray and stops once its dual bound passes the incumbent (both
verified before a node is pruned); where it gives no verified answer (semidefinite P, numerical
trouble), by ProxQP warm-started from the parent's primal-dual point, bounded below by the
Lagrangian bound of `bnb.bounds` (valid for inexact solutions). A relaxation
whose point satisfies every free group (violation ≤ feas_tol in the problem's units) is a feasible
leaf: its sides are fixed and the QP is polished to round-off to become an incumbent. Otherwise
the search branches on the most violated free group (violation of a group = min over its rows),
one child per row, warm side first, then least violated first. Depth-first until the first
incumbent, then best bound (or a hybrid with dives, or depth-first). After the root, a cheap
heuristic tries the sides at the box centre and halfway to the root's point, and with `bnb.Links`
the linked dive (`bnb.dive`) looks for a first plan family by family.
"""

from __future__ import annotations

import heapq
import logging
import math
import time

import numpy as np

from . import presolve as _presolve
from . import recording as _record
from ._errors import BnBError
from ._threads import single_threaded_blas
from .dive import Links, check_links
from .dual_active_set import ENGINES
from .problem import DisjunctiveQP
from .single import solve_single_qp
from .solution import Solution, Stats, Status
from .tree import Tree

logger = logging.getLogger(__name__)

NODE_SELECTIONS = ("hybrid", "best_bound", "depth_first")
BRANCHINGS = ("most_violated", "bound_gain")


def _check_options(prob, warm_sides, node_limit, time_limit, gap_tol, node_selection, feas_tol, branching):
    if not isinstance(prob, DisjunctiveQP):
        raise BnBError(f"prob must be a bnb.DisjunctiveQP, got {type(prob).__name__}")
    if not (isinstance(node_limit, int | np.integer) and node_limit >= 1):
        raise BnBError(f"node_limit must be a positive int, got {node_limit!r}")
    if not time_limit > 0:
        raise BnBError(f"time_limit must be positive seconds, got {time_limit!r}")
    if not (gap_tol >= 0 and math.isfinite(gap_tol)):
        raise BnBError(f"gap_tol must be a finite number ≥ 0, got {gap_tol!r}")
    if not feas_tol > 0:
        raise BnBError(f"feas_tol must be positive, got {feas_tol!r}")
    if node_selection not in NODE_SELECTIONS:
        raise BnBError(f"node_selection must be one of {NODE_SELECTIONS}, got {node_selection!r}")
    if branching not in BRANCHINGS:
        raise BnBError(f"branching must be one of {BRANCHINGS}, got {branching!r}")
    if warm_sides is None:
        return None
    w = np.asarray(warm_sides)
    if w.shape != (prob.n_groups,) or not (np.issubdtype(w.dtype, np.integer) or w.size == 0):
        raise BnBError(
            f"warm_sides must be an int array of shape ({prob.n_groups},) (one side per group, -1 "
            f"for no preference), got shape {w.shape} dtype {w.dtype}"
        )
    sizes = np.diff(prob.group_ptr)
    bad = (w < -1) | (w >= sizes)
    if bad.any():
        g = int(np.flatnonzero(bad)[0])
        raise BnBError(
            f"warm_sides[{g}] = {int(w[g])} but group {g} has {int(sizes[g])} rows: allowed -1 "
            f"(no preference) or 0..{int(sizes[g]) - 1}"
        )
    return w.astype(np.int64)


def solve(
    prob: DisjunctiveQP,
    warm_sides: np.ndarray | None = None,
    node_limit: int = 100_000,
    time_limit: float = math.inf,
    gap_tol: float = 1e-7,
    *,
    presolve: bool = True,
    node_selection: str = "best_bound",
    branching: str = "bound_gain",
    feas_tol: float = 1e-6,
    qp_eps_abs: float = 1e-7,
    qp_max_iter: int = 200,
    heuristics: bool = True,
    incumbent_node_limit: int | None = None,
    priorities: np.ndarray | None = None,
    first_feasible: bool = False,
    links: Links | None = None,
    dive_qp_limit: int = 8,
    clock=time.perf_counter,
    active_set: bool | str = True,
    incumbent_time_limit: float = math.inf,
) -> Solution:
    """Solve a disjunctive QP to global optimality by branch-and-bound.

    Args:
        prob: the problem.
        warm_sides: (n_groups,) int, a guess of the side of each group (position within the group's
            row list, -1 for no preference), e.g. the previous control step's sides shifted. Solved
            first as one QP to seed the incumbent, and tried first when branching. Never changes the
            optimum.
        node_limit: most node relaxations to solve before returning `Status.NODE_LIMIT`.
        time_limit: seconds (on ``clock``) before returning `Status.TIME_LIMIT` (checked between nodes, and
            before a node's long relaxation runs, which are shortened to fit what is left).
        gap_tol: prune nodes whose bound is within gap_tol · max(1, |incumbent|) of the incumbent.
        presolve: drop groups and rows the box decides (see `bnb.presolve`).
        node_selection: how to pick the next node once an incumbent exists (before it, always
            depth-first): "best_bound" (default; fewest nodes and best p90 in our measurements),
            "hybrid" (best bound, but dive into the preferred child after each branching) or
            "depth_first".
        branching: "bound_gain" (default): among the violated free groups, the one whose least
            promising child raises the closed-form bound of `bnb.bounds.ChildBounds` the most,
            i.e. the most violated group with violation measured in objective units
            (δ²/(2 aᵀP⁻¹a)); it falls back to "most_violated" (largest min-over-rows violation in
            the problem's units) when P is singular. Measured on MPC-like instances, bound_gain
            cuts the mean node count by ~40 %.
        feas_tol: a free group holds when one of its rows is violated by at most this (in the
            problem's units).
        qp_eps_abs: ProxQP's absolute accuracy at nodes.
        qp_max_iter: ProxQP's iteration limit at nodes.
        heuristics: without an incumbent after the root, try the sides at the box centre and at
            the midpoint between it and the root's point (`Tree.try_points`, at most 2 QPs).
        incumbent_node_limit: give up with `Status.NODE_LIMIT` (x None) when no feasible point is
            found within this many nodes (None: only ``node_limit``). Proving infeasibility can
            take far more nodes than finding a solution of a feasible problem; callers with a
            fallback (the planner's soft problem) use this to stop early.
        priorities: (n_groups,) int branching priorities (lower first), or None. Until the first
            incumbent, branching only considers the violated groups of the lowest priority
            present (``branching`` picks among them). For MPC groups, the prediction step: the
            depth-first search then settles conflicts in time order, so an infeasible early step
            is proved in a few nodes instead of after exploring every later step's sides, and
            the dive towards a first plan follows the dynamics. Never changes the optimum.
        first_feasible: stop at the first feasible point with `Status.FEASIBLE` (a feasibility
            check: callers that only need to know whether some point exists, and one of them).
        links: families of groups that tend to choose the same row (`bnb.Links`, e.g. one
            neighbour's groups over the prediction steps). When the warm sides give no
            incumbent, the linked dive of `bnb.dive` looks for a feasible point before the
            search, fixing a row in a whole family at a time. A heuristic: never changes the
            optimum.
        dive_qp_limit: most relaxations the linked dive may solve (it runs once).
        clock: the clock ``time_limit`` is counted on, a callable returning seconds (default
            wall time); ``time.thread_time`` counts this thread's CPU time only, so that a
            limited search does the same work on a loaded machine as on an idle one.
            `Solution.time` is wall time either way.
        incumbent_time_limit: seconds (on ``clock``) after which a search that has an
            incumbent returns it with `Status.TIME_LIMIT` instead of going on to prove it
            optimal (an anytime search: ``time_limit`` still bounds the search for a first
            one). Default: no such limit.
        active_set: settle node relaxations by the dual active-set method first (P ≻ 0):
            True or ``"daqp"`` runs it in DAQP's C solver, warm-started from the parent's active
            set, with the Python method of `bnb.dual_active_set` for what DAQP leaves and the
            infeasibility certificates from DAQP's elastic QP; ``"python"`` runs the Python
            method alone. False solves them with the polish and the warm-started ProxQP stages
            only. All three are independent paths to the same optima (per node on the recorded
            dense-scene problems, `bench/results/bnb/nodes.md`).

    Returns:
        `bnb.Solution`; infeasible and unbounded problems are statuses, not exceptions.

    BLAS runs on one thread during the solve (`bnb._threads`): the matrices are small, and
    multi-threaded OpenBLAS slowed the polishing solves by up to 400× on a loaded machine.
    Inside `bnb.record` (or with ``BNB_DUMP_DIR`` set) the problem and these options are saved
    first.
    """
    _record.offer(
        prob,
        dict(
            warm_sides=warm_sides,
            priorities=priorities,
            node_limit=node_limit,
            time_limit=time_limit,
            first_feasible=first_feasible,
            incumbent_node_limit=incumbent_node_limit,
            links=links,
        ),
    )
    with single_threaded_blas():
        return _solve(
            prob,
            warm_sides,
            node_limit,
            time_limit,
            gap_tol,
            presolve=presolve,
            node_selection=node_selection,
            branching=branching,
            feas_tol=feas_tol,
            qp_eps_abs=qp_eps_abs,
            qp_max_iter=qp_max_iter,
            heuristics=heuristics,
            incumbent_node_limit=incumbent_node_limit,
            priorities=priorities,
            first_feasible=first_feasible,
            links=links,
            dive_qp_limit=dive_qp_limit,
            clock=clock,
            active_set=active_set,
            incumbent_time_limit=incumbent_time_limit,
        )


def _check_priorities(prob, priorities):
    if priorities is None:
        return None
    pr = np.asarray(priorities)
    if pr.shape != (prob.n_groups,) or not (np.issubdtype(pr.dtype, np.integer) or pr.size == 0):
        raise BnBError(
            f"priorities must be an int array of shape ({prob.n_groups},) (one per "
            f"group), got shape {pr.shape} dtype {pr.dtype}"
        )
    return pr.astype(np.int64)


def _solve(
    prob,
    warm_sides,
    node_limit,
    time_limit,
    gap_tol,
    *,
    presolve,
    node_selection,
    branching,
    feas_tol,
    qp_eps_abs,
    qp_max_iter,
    heuristics,
    incumbent_node_limit,
    priorities,
    first_feasible,
    links=None,
    dive_qp_limit=8,
    clock=time.perf_counter,
    active_set=True,
    incumbent_time_limit=math.inf,
):
    t0 = time.perf_counter()
    start = clock()
    warm = _check_options(
        prob, warm_sides, node_limit, time_limit, gap_tol, node_selection, feas_tol, branching
    )
    priorities = _check_priorities(prob, priorities)
    links = check_links(prob, links)
    if not incumbent_time_limit > 0:
        raise BnBError(f"incumbent_time_limit must be positive seconds, got {incumbent_time_limit!r}")
    if active_set not in (True, False) + ENGINES:
        raise BnBError(f"active_set must be True, False or one of {ENGINES}, got {active_set!r}")
    if incumbent_node_limit is not None and not (
        isinstance(incumbent_node_limit, int | np.integer) and incumbent_node_limit >= 1
    ):
        raise BnBError(f"incumbent_node_limit must be a positive int or None, got {incumbent_node_limit!r}")
    engine = ENGINES[0] if active_set is True else active_set
    if prob.n_groups == 0 and active_set and time_limit > 0 and clock() - start <= time_limit:
        single = solve_single_qp(prob, feas_tol, gap_tol, warm is not None, t0, engine)
        if single is not None:
            return single
    red = _presolve.presolve(prob) if presolve else _presolve.identity(prob)
    tree = Tree(
        prob,
        red,
        gap_tol=gap_tol,
        feas_tol=feas_tol,
        branching=branching,
        eps_abs=qp_eps_abs,
        max_iter=qp_max_iter,
        priorities=None if priorities is None else priorities[red.group_ids],
        active_set=engine,
    )
    tree.clock = clock
    tree.deadline = start + time_limit
    if red.report.infeasible:
        logger.debug("%s", red.report.summary())
        return tree.solution(Status.INFEASIBLE, t0, -math.inf, warm)
    warm_row = tree.map_warm(warm)
    root_warm = None
    # With no warm side left to fix (no group kept, or none with a preference), the warm QP is
    # the root relaxation itself: the root node solves it once, and its result counts as the warm
    # sides' (`Stats.warm_sides_feasible`).
    warm_is_root = warm_row is not None and not (warm_row >= 0).any()
    if warm_row is not None and not warm_is_root:
        root_warm = tree.try_warm(warm_row, t0)
    seq = 0
    # open nodes: (key = lower bound, -depth, seq, node); a stack until the first incumbent
    empty = np.zeros(0, np.int64)
    stack: list = [(-math.inf, 0, seq, ((empty, empty), root_warm))]
    heap: list = []
    dive = None
    lower_dropped = math.inf  # bounds of nodes left unresolved
    status = None
    dive_pending = links is not None and dive_qp_limit > 0
    if dive_pending and not warm_is_root:
        if not tree.has_incumbent:
            tree.linked_dive(links, t0, dive_qp_limit)
        dive_pending = False
    while stack or heap or dive is not None:
        if first_feasible and tree.has_incumbent:
            status = Status.FEASIBLE
            break
        if tree.nodes >= node_limit or (
            incumbent_node_limit is not None and not tree.has_incumbent and tree.nodes >= incumbent_node_limit
        ):
            status = Status.NODE_LIMIT
            break
        now = clock()
        if now > tree.deadline or (tree.has_incumbent and now > start + incumbent_time_limit):
            status = Status.TIME_LIMIT
            break
        if dive is not None:
            item, dive = dive, None
        elif stack:
            item = stack.pop()
        else:
            item = heapq.heappop(heap)
        key, _, _, (node, wstart) = item
        if key >= tree.threshold():
            tree.note_pruned(key)
            continue
        out = tree.process(node, wstart, key, t0)
        if out.unbounded:
            status = Status.UNBOUNDED
            break
        if out.unresolved:
            lower_dropped = min(lower_dropped, key)
        if node[0].size == 0 and warm_is_root:
            tree.warm_value = tree.incumbent if tree.has_incumbent else None
            if dive_pending and not tree.has_incumbent:
                tree.linked_dive(links, t0, dive_qp_limit)
            dive_pending = False
        if node[0].size == 0 and not tree.has_incumbent and heuristics and out.warm is not None:
            centre = tree.box_centre
            points = [] if centre is None else [centre, 0.5 * (centre + out.warm[0])]
            tree.try_points(points, out.warm, t0)
        if not out.children:
            continue
        depth = node[0].size + 1
        items = []
        for child, child_key in out.children:
            seq += 1
            items.append((child_key, -depth, seq, (child, out.warm)))
        if not tree.has_incumbent or node_selection == "depth_first":
            stack.extend(reversed(items))
            continue
        if stack:  # first incumbent found: from now on best bound
            for it in stack:
                heapq.heappush(heap, it)
            stack = []
        if node_selection == "hybrid":
            dive = items[0]
            items = items[1:]
        for it in items:
            heapq.heappush(heap, it)
    if status is None and tree.timed_out:
        status = Status.TIME_LIMIT
    if status is None:
        if tree.unresolved:
            status = Status.NUMERICAL
        else:
            status = Status.OPTIMAL if tree.has_incumbent else Status.INFEASIBLE
        bound = min(tree.pruned_min, lower_dropped, tree.incumbent)
    elif status is Status.UNBOUNDED:
        bound = -math.inf
    else:
        open_keys = [it[0] for it in stack] + [it[0] for it in heap]
        if dive is not None:
            open_keys.append(dive[0])
        bound = min([tree.pruned_min, lower_dropped, tree.incumbent, *open_keys])
    return tree.solution(status, t0, bound, warm)


__all__ = ["solve", "Solution", "Stats", "Status"]
