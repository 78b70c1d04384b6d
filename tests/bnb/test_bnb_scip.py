"""bnb against SCIP (PySCIPOpt) on the big-M export of MPC-like instances."""

import numpy as np
import pytest
from bnb_instances import mpc_instance
from bnb_references import scip_big_m

import bnb

pytest.importorskip("pyscipopt")

REL = 1e-6


def _compare(prob):
    ref = scip_big_m(prob, time_limit=300.0)
    assert ref.status == "optimal", ref.status
    sol = bnb.solve(prob)
    assert sol.status is bnb.Status.OPTIMAL
    assert abs(sol.objective - ref.objective) <= REL * max(1.0, abs(ref.objective)), (
        sol.objective,
        ref.objective,
    )
    assert prob.violation(sol.x) <= 1e-6
    # warm sides (SCIP's choice, then a shifted one) never change the optimum
    for warm in (ref.sides, np.roll(ref.sides, 1)):
        again = bnb.solve(prob, warm_sides=warm)
        assert abs(again.objective - sol.objective) <= REL * max(1.0, abs(sol.objective))
    return sol, ref


FAST = [(10, 10, 0), (10, 10, 1), (12, 9, 2)]
SLOW = [(N, nn, seed) for seed, (N, nn) in enumerate([(10, 10), (10, 12), (12, 9), (15, 7), (20, 5)] * 4)]


@pytest.mark.parametrize("N, n_neighbours, seed", FAST)
def test_scip_mpc_fast(N, n_neighbours, seed):
    prob = mpc_instance(N, n_neighbours, seed=seed)
    assert prob.n_groups >= 100
    _compare(prob)


def test_scip_soft_variant():
    prob = mpc_instance(6, 3, seed=4, soft=True)
    assert prob.lambda_min == 0.0  # slacks: P only semidefinite
    sol, _ = _compare(prob)
    assert sol.x[12:].min() >= -1e-9


@pytest.mark.slow
@pytest.mark.parametrize("N, n_neighbours, seed", SLOW)
def test_scip_mpc_many(N, n_neighbours, seed):
    prob = mpc_instance(N, n_neighbours, seed=100 + seed)
    assert prob.n_groups >= 100
    _compare(prob)
