"""bnb against SCIP on problems the planner handed to bnb in dense scenes (`bench/dump_problems.py`,
a few small ones kept under data/dense/): velocity-obstacle groups per neighbour and step, polygon
obstacle groups with more sides, and an infeasible one."""

import math
from pathlib import Path

import pytest
from bnb_references import scip_big_m

import bnb

pytest.importorskip("pyscipopt")

REL = 1e-6
FILES = sorted((Path(__file__).parent / "data" / "dense").glob("*.npz"))


def test_the_dumped_set_is_there():
    assert len(FILES) >= 5


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_dumped_problem_matches_scip(path):
    prob = bnb.DisjunctiveQP.load(path)
    ref = scip_big_m(prob, time_limit=120.0)
    assert ref.status in ("optimal", "infeasible"), ref.status
    sol = bnb.solve(prob)
    if math.isinf(ref.objective):
        assert sol.status is bnb.Status.INFEASIBLE, sol
        return
    assert sol.status is bnb.Status.OPTIMAL, sol
    assert abs(sol.objective - ref.objective) <= REL * max(1.0, abs(ref.objective)), (
        sol.objective,
        ref.objective,
    )
    assert prob.violation(sol.x) <= 1e-6
    # SCIP's sides as warm sides never change the optimum
    again = bnb.solve(prob, warm_sides=ref.sides)
    assert abs(again.objective - sol.objective) <= REL * max(1.0, abs(sol.objective))
