"""DisjunctiveQP: validation, evaluation, file format, big-M export, public API."""

import numpy as np
import pytest
from bnb_instances import mpc_instance, random_small
from hypothesis import given, settings
from hypothesis import strategies as st

import bnb


def _data(n=3, m=4):
    rng = np.random.default_rng(0)
    Lm = rng.standard_normal((n, n))
    return dict(
        P=Lm @ Lm.T + np.eye(n),
        q=rng.standard_normal(n),
        A=rng.standard_normal((m, n)),
        l=-np.ones(m),
        u=np.ones(m),
        groups=[np.array([0, 1]), np.array([2])],
    )


def test_public_api():
    for name in (
        "DisjunctiveQP",
        "solve",
        "Solution",
        "Status",
        "BigM",
        "BnBError",
        "Stats",
        "PresolveReport",
        "Groups",
        "__version__",
    ):
        assert hasattr(bnb, name)
        assert name in bnb.__all__
    assert isinstance(bnb.__version__, str)
    assert issubclass(bnb.BnBError, ValueError)
    assert all(isinstance(s.value, str) and len(s.value) > 20 for s in bnb.Status)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(P=np.ones((3, 2))), r"P must be a square"),
        (dict(P=np.diag([1.0, np.nan, 1.0])), r"P must be finite, got nan at index \(1, 1\)"),
        (dict(P=np.array([[1.0, 2.0, 0], [0, 1, 0], [0, 0, 1]])), r"P must be symmetric"),
        (dict(P=np.diag([1.0, -1.0, 1.0])), r"positive semidefinite.*-1"),
        (dict(q=np.ones(2)), r"q must have shape \(3,\), got shape \(2,\)"),
        (dict(q=np.array([1.0, np.inf, 0])), r"q must be finite, got inf at index \(1,\)"),
        (dict(A=np.ones((4, 2))), r"A must have shape \(m, 3\)"),
        (dict(A=np.full((4, 3), np.inf)), r"A must be finite"),
        (dict(l=np.ones(3)), r"l must have shape \(4,\)"),
        (dict(l=np.array([-1.0, 2.0, -1, -1])), r"l > u at index 1: 2.0 > 1.0"),
        (dict(l=np.array([-1.0, np.nan, -1, -1])), r"l contains NaN at index 1"),
        (dict(groups=[np.array([0, 7])]), r"group 0 holds row index 7, out of range: A has 4 rows"),
        (dict(groups=[np.array([-1])]), r"out of range"),
        (dict(groups=[np.array([], int)]), r"group 0 must be a non-empty"),
        (dict(groups=[np.array([0, 1]), np.array([1, 2])]), r"row 1 appears more than once"),
        (dict(groups=[np.array([0, 0])]), r"row 0 appears more than once"),
        (dict(groups=[np.array([0.5])]), r"integer row indices"),
        (dict(groups=42), r"groups must be a sequence"),
    ],
)
def test_validation_errors(change, match):
    data = {**_data(), **change}
    with pytest.raises(bnb.BnBError, match=match):
        bnb.DisjunctiveQP(**data)


def test_psd_check_is_exact_for_every_matrix_when_many_share_one():
    """The eigenvalue check is cached by the matrix's bytes: a matrix that differs from a cached
    PSD one in one entry is still checked (and refused when indefinite); lambda_min matches
    numpy's for each."""
    data = _data()
    for _ in range(3):
        assert bnb.DisjunctiveQP(**data).lambda_min == pytest.approx(np.linalg.eigvalsh(data["P"])[0])
    bad = data["P"].copy()
    bad[0, 0] = -50.0
    with pytest.raises(bnb.BnBError, match="positive semidefinite"):
        bnb.DisjunctiveQP(**{**data, "P": bad})
    big = np.diag(np.r_[np.ones(299), -1.0])  # beyond the cached size: decomposed directly
    with pytest.raises(bnb.BnBError, match="positive semidefinite"):
        bnb.DisjunctiveQP(P=big, q=np.zeros(300), A=np.zeros((0, 300)), l=[], u=[], groups=[])


def test_box_and_const_validation():
    with pytest.raises(bnb.BnBError, match=r"lb > ub at index 0"):
        bnb.DisjunctiveQP(**_data(), lb=np.array([1.0, 0, 0]), ub=np.zeros(3))
    with pytest.raises(bnb.BnBError, match=r"const must be finite"):
        bnb.DisjunctiveQP(**_data(), const=np.inf)


def test_accepts_psd_lists_and_no_groups():
    prob = bnb.DisjunctiveQP(
        [[1.0, 0], [0, 0]], [0, 1], [[1.0, 1.0]], [0.0], [np.inf], [], lb=[-1, -1], ub=[1, 1]
    )
    assert prob.n_groups == 0 and prob.always_on.tolist() == [0]
    assert prob.lambda_min == 0.0
    sol = bnb.solve(prob)
    assert sol.status is bnb.Status.OPTIMAL
    np.testing.assert_allclose(sol.x, [1.0, -1.0], atol=1e-7)


def test_save_load_roundtrip(tmp_path):
    prob = mpc_instance(N=6, n_neighbours=2, seed=3)
    path = tmp_path / "inst.npz"
    prob.save(path)
    with np.load(path, allow_pickle=False) as f:
        assert set(f.files) == {"P", "q", "A", "l", "u", "lb", "ub", "const", "group_rows", "group_ptr"}
    back = bnb.DisjunctiveQP.load(path)
    for name in ("P", "q", "A", "l", "u", "lb", "ub", "group_rows", "group_ptr"):
        np.testing.assert_array_equal(getattr(back, name), getattr(prob, name))
    assert back.const == prob.const
    np.savez(tmp_path / "bad.npz", P=prob.P)
    with pytest.raises(bnb.BnBError, match="missing arrays"):
        bnb.DisjunctiveQP.load(tmp_path / "bad.npz")


def test_big_m_is_exact_at_the_optimum():
    rng = np.random.default_rng(5)
    prob = random_small(rng, n=3, n_groups=2, rows_per_group=2, n_always=1)
    big = bnb.to_big_m(prob, M=1e4)
    nb = prob.group_rows.size
    assert big.P.shape == (prob.n + nb,) * 2 and big.integer.sum() == nb
    assert big.M_required <= 1e4
    sol = bnb.solve(prob)
    if sol.x is None:
        return
    # a big-M point from the solution: z = 1 exactly on the rows that hold
    holds = prob.row_violation(sol.x)[prob.group_rows] <= 1e-9
    y = np.concatenate([sol.x, holds.astype(float)])
    a = big.A @ y
    assert np.all(a >= big.l - 1e-7) and np.all(a <= big.u + 1e-7)
    obj = 0.5 * y @ big.P @ y + big.q @ y + big.const
    assert obj == pytest.approx(sol.objective, rel=1e-12)
    sides = big.sides(y)
    for g, rows in enumerate(prob.groups):
        assert prob.row_violation(sol.x)[rows[sides[g]]] <= 1e-9
    with pytest.raises(bnb.BnBError, match="M must be"):
        bnb.to_big_m(prob, M=-1.0)


def test_solve_option_errors():
    prob = mpc_instance(N=4, n_neighbours=1, seed=0)
    with pytest.raises(bnb.BnBError, match=r"warm_sides must be an int array of shape \(4,\)"):
        bnb.solve(prob, warm_sides=np.zeros(3, int))
    with pytest.raises(bnb.BnBError, match=r"warm_sides\[1\] = 2 but group 1 has 2 rows"):
        bnb.solve(prob, warm_sides=np.array([0, 2, 0, 0]))
    with pytest.raises(bnb.BnBError, match="node_limit"):
        bnb.solve(prob, node_limit=0)
    with pytest.raises(bnb.BnBError, match="node_selection"):
        bnb.solve(prob, node_selection="random")
    with pytest.raises(bnb.BnBError, match="prob must be"):
        bnb.solve("not a problem")


def test_two_dimensional_groups_equal_the_list_form():
    rng = np.random.default_rng(0)
    P, q = np.eye(3), rng.normal(size=3)
    A = rng.normal(size=(7, 3))
    l, u = -np.ones(7), np.ones(7)
    grid = np.array([[1, 2], [3, 4], [5, 6]])
    a = bnb.DisjunctiveQP(P, q, A, l, u, grid)
    b = bnb.DisjunctiveQP(P, q, A, l, u, [np.array(g) for g in grid])
    np.testing.assert_array_equal(a.group_rows, b.group_rows)
    np.testing.assert_array_equal(a.group_ptr, b.group_ptr)
    with pytest.raises(bnb.BnBError, match="group 2 holds row index 9, out of range"):
        bnb.DisjunctiveQP(P, q, A, l, u, np.array([[1, 2], [3, 4], [5, 9]]))
    with pytest.raises(bnb.BnBError, match="more than once"):
        bnb.DisjunctiveQP(P, q, A, l, u, np.array([[1, 2], [2, 4]]))


def test_csr_groups_equal_the_list_form_and_are_validated():
    data = _data(m=6)
    lists = [np.array([0, 1, 2]), np.array([3]), np.array([4, 5])]
    ref = bnb.DisjunctiveQP(**{**data, "groups": lists})
    csr = bnb.DisjunctiveQP(**{**data, "groups": bnb.Groups(np.arange(6), np.array([0, 3, 4, 6]))})
    np.testing.assert_array_equal(csr.group_rows, ref.group_rows)
    np.testing.assert_array_equal(csr.group_ptr, ref.group_ptr)
    assert all(np.array_equal(a, b) for a, b in zip(csr.groups, ref.groups, strict=True))
    for rows, ptr, match in [
        (np.arange(6), np.array([0, 3, 3, 6]), "increase strictly"),
        (np.arange(6), np.array([0, 3, 5]), "end at len"),
        (np.array([0, 1, 9]), np.array([0, 1, 3]), "group 1 holds row index 9"),
        (np.array([0, 1, 1]), np.array([0, 1, 3]), "more than once"),
        (np.arange(3.0), np.array([0, 3]), "integer"),
    ]:
        with pytest.raises(bnb.BnBError, match=match):
            bnb.DisjunctiveQP(**{**data, "groups": bnb.Groups(rows, ptr)})


def test_groups_are_a_read_only_view_equal_to_the_split_arrays():
    P = np.eye(2)
    A = np.vstack([np.eye(2)] * 3)
    prob = bnb.DisjunctiveQP(P, np.zeros(2), A, -np.ones(6), np.ones(6), [[0, 1], [2], [3, 4, 5]])
    expect = (np.array([0, 1]), np.array([2]), np.array([3, 4, 5]))
    view = prob.groups
    assert isinstance(view, bnb.GroupView) and len(view) == 3
    assert view == expect and view != expect[:2]
    np.testing.assert_array_equal(view[-1], [3, 4, 5])
    assert all(np.array_equal(a, b) for a, b in zip(view[1:], expect[1:], strict=True))
    assert [list(g) for g in view] == [[0, 1], [2], [3, 4, 5]]
    with pytest.raises(IndexError):
        view[3]
    with pytest.raises(ValueError):
        view[0][0] = 5
    assert repr(view).startswith("(array([0, 1])")
    again = bnb.DisjunctiveQP(P, np.zeros(2), A, -np.ones(6), np.ones(6), view)
    assert again.groups == view
    np.testing.assert_array_equal(again.group_ptr, prob.group_ptr)
    empty = bnb.DisjunctiveQP(P, np.zeros(2), A, -np.ones(6), np.ones(6), [])
    assert len(empty.groups) == 0 and empty.groups == ()


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), open_box=st.booleans())
def test_row_ranges_are_the_extremes_over_the_box_corners(seed, open_box):
    """Against every corner of the box (finite), and entry by entry with ±inf ends (open)."""
    import itertools

    from bnb.problem import row_ranges

    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 5)), int(rng.integers(1, 6))
    A = rng.normal(size=(m, n)) * (rng.uniform(size=(m, n)) < 0.8)  # some exact zeros
    lb = -rng.uniform(0, 3, n)
    ub = lb + rng.uniform(0, 3, n)
    if open_box:
        lb[rng.uniform(size=n) < 0.4] = -np.inf
        ub[rng.uniform(size=n) < 0.4] = np.inf
    amin, amax = row_ranges(A, lb, ub)
    if not open_box:
        corners = np.array(list(itertools.product(*zip(lb, ub, strict=True))))
        values = corners @ A.T
        assert np.allclose(amin, values.min(0), rtol=1e-12, atol=1e-12)
        assert np.allclose(amax, values.max(0), rtol=1e-12, atol=1e-12)
        return
    for r in range(m):
        lo = sum(a * (lb[j] if a > 0 else ub[j]) for j, a in enumerate(A[r]) if a != 0)
        hi = sum(a * (ub[j] if a > 0 else lb[j]) for j, a in enumerate(A[r]) if a != 0)
        assert np.isclose(amin[r], lo, rtol=1e-12) or amin[r] == lo
        assert np.isclose(amax[r], hi, rtol=1e-12) or amax[r] == hi


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), groups=st.integers(0, 3))
def test_with_vectors_equals_a_fresh_problem(seed, groups):
    """A problem with new vectors from `with_vectors` is the problem built from scratch: same
    fields, same optimum, and the original is unchanged (a stale cached row range would show)."""
    rng = np.random.default_rng(seed)
    base = random_small(rng, n=3, n_groups=groups, rows_per_group=2, n_always=2)
    _ = base.box_ranges  # cached on the original: must not leak into the copy
    m, n = base.m, base.n
    lo = rng.uniform(-3.0, 0.0, m)
    new = dict(
        q=rng.standard_normal(n),
        l=lo,
        u=lo + rng.uniform(0.0, 3.0, m),
        lb=-rng.uniform(0.5, 2.0, n),
        ub=rng.uniform(0.5, 2.0, n),
        const=float(rng.standard_normal()),
    )
    copy = base.with_vectors(**new)
    fresh = bnb.DisjunctiveQP(
        base.P,
        new["q"],
        base.A,
        new["l"],
        new["u"],
        list(base.groups),
        lb=new["lb"],
        ub=new["ub"],
        const=new["const"],
    )
    for name in ("P", "q", "A", "l", "u", "lb", "ub", "group_rows", "group_ptr", "always_on"):
        np.testing.assert_array_equal(getattr(copy, name), getattr(fresh, name))
        assert not getattr(copy, name).flags.writeable
    assert copy.const == fresh.const and copy.lambda_min == fresh.lambda_min
    for a, b in zip(copy.box_ranges, fresh.box_ranges, strict=True):
        np.testing.assert_array_equal(a, b)
    s1, s2 = bnb.solve(copy), bnb.solve(fresh)
    assert s1.status == s2.status
    if s1.x is not None:
        assert s1.objective == pytest.approx(s2.objective, rel=1e-9, abs=1e-9)
    keep = base.with_vectors(q=new["q"])  # None keeps a field
    np.testing.assert_array_equal(keep.l, base.l)
    np.testing.assert_array_equal(keep.ub, base.ub)
    assert keep.const == base.const


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(q=np.ones(2)), r"q must have shape \(3,\)"),
        (dict(q=np.array([1.0, np.inf, 0])), r"q must be finite"),
        (dict(l=np.array([-1.0, 2.0, -1, -1])), r"l > u at index 1"),
        (dict(u=np.array([1.0, 1.0, np.nan, 1.0])), r"u contains NaN at index 2"),
        (dict(lb=np.ones(3), ub=np.zeros(3)), r"lb > ub at index 0"),
        (dict(const=np.inf), r"const must be finite"),
    ],
)
def test_with_vectors_checks_what_it_replaces(change, match):
    base = bnb.DisjunctiveQP(**_data())
    with pytest.raises(bnb.BnBError, match=match):
        base.with_vectors(**change)
