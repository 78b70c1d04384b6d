"""Edge inputs of `bnb`: NaN points, rows that can never hold, files that are not bnb's format."""

import numpy as np
import pytest

import bnb


def _prob(l0, u0, **box):
    """min ½|x|² with one group {row 0: l0 ≤ x_0 ≤ u0, row 1: 1 ≤ x_1 ≤ 2}: optimum (0, 1)."""
    return bnb.DisjunctiveQP(
        np.eye(2), np.zeros(2), np.eye(2), [l0, 1.0], [u0, 2.0], [np.array([0, 1])], **box
    )


def test_violation_of_a_nan_point_is_inf():
    prob = _prob(-1.0, 1.0, lb=-np.ones(2), ub=np.ones(2))
    for x in ([np.nan, 0.0], [0.0, np.nan], [np.nan, np.nan]):
        assert prob.violation(np.array(x)) == np.inf
        assert np.isposinf(prob.row_violation(np.array(x))).any()
    assert prob.violation(np.zeros(2)) == 0.0


@pytest.mark.parametrize("presolve", [True, False])
@pytest.mark.parametrize("box", [{}, dict(lb=-10 * np.ones(2), ub=10 * np.ones(2))])
@pytest.mark.parametrize("bounds", [(np.inf, np.inf), (-np.inf, -np.inf)])
def test_a_grouped_row_that_can_never_hold_leaves_the_others(bounds, box, presolve):
    # l = +inf (or u = -inf): "x_0 >= +inf" holds nowhere; the group's other row still can.
    sol = bnb.solve(_prob(*bounds, **box), presolve=presolve)
    assert sol.status is bnb.Status.OPTIMAL
    np.testing.assert_allclose(sol.x, [0.0, 1.0], atol=1e-6)
    assert sol.sides.tolist() == [1]


def test_a_group_whose_rows_never_hold_is_infeasible():
    prob = bnb.DisjunctiveQP(
        np.eye(1), np.zeros(1), np.ones((2, 1)), [np.inf, np.inf], [np.inf, np.inf], [np.array([0, 1])]
    )
    for presolve in (True, False):
        assert bnb.solve(prob, presolve=presolve).status is bnb.Status.INFEASIBLE


def test_load_refuses_pickled_arrays(tmp_path):
    path = tmp_path / "pickled.npz"
    P = np.empty(1, dtype=object)
    P[0] = {"not": "an array"}
    np.savez(
        path,
        P=P,
        q=np.zeros(1),
        A=np.zeros((0, 1)),
        l=np.zeros(0),
        u=np.zeros(0),
        group_rows=np.zeros(0, np.int64),
        group_ptr=np.zeros(1, np.int64),
    )
    with pytest.raises(bnb.BnBError, match="pickle"):
        bnb.DisjunctiveQP.load(path)


@pytest.mark.parametrize("content", [b"", b"\x00\x01 random bytes \xff" * 50, None])
def test_load_reports_unreadable_files(tmp_path, content):
    path = tmp_path / "bad.npz"
    if content is None:  # a truncated real file
        _prob(-1.0, 1.0).save(tmp_path / "good.npz")
        content = (tmp_path / "good.npz").read_bytes()[:200]
    path.write_bytes(content)
    with pytest.raises(bnb.BnBError, match="bad.npz"):
        bnb.DisjunctiveQP.load(path)
    with pytest.raises(bnb.BnBError, match="no such file"):
        bnb.DisjunctiveQP.load(tmp_path / "missing.npz")


def test_bnb_errors_derive_from_the_input_error_base():
    assert issubclass(bnb.BnBError, bnb.InputError) and issubclass(bnb.BnBError, ValueError)
    assert "InputError" in bnb.__all__
