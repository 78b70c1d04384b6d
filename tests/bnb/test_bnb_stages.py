"""The node's relaxation stages (`bnb.tree.Tree.process`) when ProxQP neither solves nor
certifies a relaxation: an LP check prunes an infeasible one before the long runs, and the long
runs are not started past the time limit."""

from __future__ import annotations

import time

import numpy as np

import bnb
from bnb import dual_active_set, node_stages, relaxation, tree


def _stuck(monkeypatch, seconds=0.0):
    """Make every ProxQP run end at its iteration limit, unsolved and uncertified, and the
    active-set polish of its iterates and the dual active-set method fail."""
    calls = []

    def solve(self, l, u, warm=None, eps_abs=None, max_iter=None, rows=None, robust=False):
        calls.append(max_iter)
        if seconds:
            time.sleep(seconds)
        return relaxation.QPResult(
            relaxation.QPStatus.UNKNOWN, np.zeros(self.n), np.zeros(self.m + self.n), 1, max(seconds, 1e-4)
        )

    monkeypatch.setattr(relaxation.Relaxation, "solve", solve)
    monkeypatch.setattr(tree, "polish", lambda *args, **kwargs: None)
    monkeypatch.setattr(node_stages, "polish", lambda *args, **kwargs: None)

    def no_answer(self, l, u, lb, ub, rows, *args, **kwargs):
        return dual_active_set.ActiveSetResult(
            dual_active_set.ActiveSetStatus.FAILED, np.zeros(self.n), np.zeros(self.m + self.n), -np.inf, 0
        )

    monkeypatch.setattr(dual_active_set.DualActiveSet, "solve", no_answer)
    return calls


def _qp(l0):
    """x0 + x1 ≥ l0 always on, and one group "x0 − x1 ≥ 0.5 or x1 − x0 ≥ 0.5", in [-1, 1]²."""
    A = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0]])
    return bnb.DisjunctiveQP(
        np.eye(2),
        np.zeros(2),
        A,
        np.array([l0, 0.5, 0.5]),
        np.full(3, np.inf),
        bnb.Groups(np.array([1, 2]), np.array([0, 2])),
        lb=-np.ones(2),
        ub=np.ones(2),
    )


def test_an_lp_infeasible_root_costs_two_runs(monkeypatch):
    qp = _qp(2.5)  # x0 + x1 ≥ 2.5 is impossible in the box
    calls = _stuck(monkeypatch)
    sol = bnb.solve(qp, presolve=False, heuristics=False)
    assert sol.status is bnb.Status.INFEASIBLE
    assert calls == [15, 50]  # the long (200) and cold runs were never started


def test_no_long_run_starts_past_the_time_limit(monkeypatch):
    qp = _qp(1.0)  # feasible
    calls = _stuck(monkeypatch, seconds=0.01)
    sol = bnb.solve(qp, presolve=False, heuristics=False, time_limit=0.015)
    assert sol.status is bnb.Status.TIME_LIMIT
    assert None not in calls and len(calls) <= 3
