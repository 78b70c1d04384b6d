"""Inputs refused with what they accept: `jvo.Params` field types, scenario ranges, run sizes."""

import pickle
import re

import numpy as np
import pytest

import jvo
from jvo import limits, study
from jvo.params import REMOVED_FIELDS


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(horizon="ten"), r"horizon must be an integer >= 1, got 'ten'"),
        (dict(horizon=True), r"horizon must be an integer >= 1, got True"),
        (dict(horizon=2.5), r"horizon must be an integer >= 1"),
        (dict(solver=dict(node_limit=False)), r"solver.node_limit must be an integer >= 1"),
        (dict(solver=3), r"solver must be a jvo.SolverOptions or a table of its fields, got 3"),
        (dict(solver=dict(budget=1)), r"unknown Params field 'solver.budget'; the fields of solver are"),
        (dict(delta="abc"), r"delta must be a number in \(0, 0.5\), got 'abc'"),
        (dict(delta=np.nan), r"delta must be a number in \(0, 0.5\)"),
        (dict(tau=True), r"tau must be a positive finite number"),
        (dict(vo_horizon="1"), r"vo_horizon must be None or a positive finite number"),
        (dict(neighbours=dict(window=0.0)), r"neighbours.window must be None or a positive finite number"),
        (dict(neighbours="some"), r"neighbours.rule must be one of 'all', 'radius', 'knn', 'ttc'"),
        (dict(neighbours=3), r"neighbours must be a jvo.Neighbours, a rule string or a table"),
        (dict(guide=1), r"guide must be True or False"),
        (dict(Q="abc"), r"Q must be a \(4, 4\) matrix or a diagonal of 4 numbers"),
        (dict(Q=[[1, 2], [3]]), r"Q must be a \(4, 4\) matrix"),
    ],
)
def test_params_refuse_values_of_the_wrong_type(change, match):
    with pytest.raises(jvo.ParamsError, match=match):
        jvo.Params(**change)


def test_params_keep_accepting_numbers_of_any_numeric_type():
    p = jvo.Params(
        horizon=np.int64(7),
        solver=jvo.SolverOptions(node_limit=50.0),
        delta=np.float32(0.25),
        vo_horizon=None,
    )
    assert p.horizon == 7 and type(p.horizon) is int and p.solver.node_limit == 50
    assert type(p.solver.node_limit) is int
    assert p.delta == pytest.approx(0.25)


@pytest.mark.parametrize(
    "name, text, value",
    [
        ("horizon", "12", 12),
        ("delta", "0.05", 0.05),
        ("guide", "false", False),
        ("guide", "1", True),
        ("vo_horizon", "none", None),
        ("neighbours", "knn", "knn"),
        ("neighbours.rule", "radius", "radius"),
        ("neighbours.window", "none", None),
        ("neighbours.k", "3", 3),
        ("solver.time_budget", "0.05", 0.05),
        ("solver.branch_by_step", "false", False),
        ("Q", "[10,10,0.1,0.1]", (10, 10, 0.1, 0.1)),
        ("R", "[[1,0],[0,2]]", ((1, 0), (0, 2))),
    ],
)
def test_parse_field_uses_the_field_types(name, text, value):
    parsed = jvo.Params.parse_field(name, text)
    assert parsed == value and type(parsed) is type(value)
    hash(parsed)
    jvo.Params().replace(**{name: parsed})


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("horizon", "ten", "horizon must be an integer >= 1, got 'ten'"),
        ("horizon", "true", "horizon must be an integer"),
        ("horizon", "0", "horizon must be"),
        ("delta", "abc", r"delta must be a number in \(0, 0.5\), got 'abc'"),
        ("guide", "maybe", "guide must be true or false"),
        ("Q", "[1, true]", "numbers only"),
        ("Q", "{}", "JSON list"),
        ("model", "x", "unknown Params field 'model'"),
        ("neighbours", "some", "neighbours.rule must be one of 'all'"),
        ("solver", "1", "solver is a group of fields: set one of solver.node_limit"),
        ("solver.budget", "1", "unknown Params field 'solver.budget'; the fields of solver are"),
        ("horizon.x", "1", r"unknown Params field 'horizon.x'"),
        ("solver.node_limit", "1.5", "solver.node_limit must be an integer >= 1"),
        ("colour", "red", "unknown Params field 'colour'"),
    ],
)
def test_parse_field_names_the_field_and_what_it_accepts(name, text, match):
    with pytest.raises(jvo.ParamsError, match=match):
        jvo.Params.parse_field(name, text)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(starts=[[1e300, 0.0], [0.0, 1.0]]), r"starts\[0, 0\] = 1e\+300 m is out of range"),
        (dict(goals=[[0.0, 0.0], [0.0, -2e6]]), r"goals\[1, 1\]"),
        (dict(radii=[0.2, 5e6]), r"radii\[1\]"),
        (dict(duration=True), "duration must be a positive number"),
        (dict(noise="2"), "noise"),
    ],
)
def test_scenario_ranges(change, match):
    base = dict(starts=[[0.0, 0.0], [0.0, 1.0]], goals=[[1.0, 0.0], [1.0, 1.0]], radii=[0.2, 0.2])
    with pytest.raises(jvo.ScenarioError, match=match):
        jvo.Scenario(**{**base, **change})


def test_memory_estimate_refuses_what_would_not_fit(monkeypatch):
    monkeypatch.delenv("JVO_MEMORY_LIMIT_GB", raising=False)
    small = limits.memory_estimate(4, 20, 100)
    assert small < 0.1 * 2**30  # the paper's 4-agent task: tens of MB
    assert limits.memory_estimate(4, 40, 100) > 3 * small  # quadratic in the horizon
    assert limits.check_run(20, 25, 250) == limits.memory_estimate(20, 25, 250)
    for n, N, T in ((4, 2000, 100), (4, 100_000, 100), (4, 20, 2 * 10**13), (100_000, 1, 1)):
        with pytest.raises(jvo.ResourceError, match="above the limit of 4 GiB"):
            limits.check_run(n, N, T)
    with pytest.raises(jvo.ResourceError, match="100000 agents"):
        jvo.scenarios.antipodal_circle(100_000, 1e4, 0.01)
    monkeypatch.setenv("JVO_MEMORY_LIMIT_GB", "64")
    assert limits.check_run(4, 2000, 100) > 4 * 2**30
    monkeypatch.setenv("JVO_MEMORY_LIMIT_GB", "-1")
    with pytest.raises(jvo.ResourceError, match="JVO_MEMORY_LIMIT_GB must be a positive number"):
        limits.memory_limit()


def test_scenario_files_must_be_utf8(tmp_path):
    text = "[[agents]]\nstart = [0.0, 0.0]\ngoal = [1.0, 0.0]\n"
    (tmp_path / "u16.toml").write_text(text, encoding="utf-16")
    with pytest.raises(jvo.ScenarioError, match="not UTF-8 text .a UTF-16 file."):
        jvo.scenarios.load(tmp_path / "u16.toml")
    (tmp_path / "latin1.toml").write_bytes(text.replace("agents", "agénts").encode("latin-1"))
    with pytest.raises(jvo.ScenarioError, match="not UTF-8 text"):
        jvo.scenarios.load(tmp_path / "latin1.toml")


def test_scenario_save_writes_through_a_unique_temporary_file(tmp_path):
    other = tmp_path / "s.toml.tmp"  # another writer's file under the old fixed name
    other.write_text("busy")
    path = jvo.scenarios.save(jvo.scenarios.antipodal_circle(2), tmp_path / "s.toml")
    assert other.read_text() == "busy"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml", "s.toml.tmp"]
    assert jvo.scenarios.load(path).n_agents == 2


@pytest.mark.parametrize("name", sorted(REMOVED_FIELDS))
def test_removed_params_fields_say_what_replaced_them(name, tmp_path):
    """A field of an earlier version, in ``Params(...)``, ``replace``, ``--set`` text, a study's
    fixed parameters or a scenario file, is refused with the note of
    `jvo.params.REMOVED_FIELDS` (removed, or moved into a group), not as an unknown name."""
    note = REMOVED_FIELDS[name]
    verb = note.split(":")[0]  # "removed" or "moved"
    said = f"jvo.Params.{name} was {verb}"
    if verb == "moved":
        assert re.search(r"use `(neighbours|solver)\.\w+`", note)
    with pytest.raises(jvo.ParamsError, match=said):
        jvo.Params(**{name: 1})
    with pytest.raises(jvo.ParamsError, match=said):
        jvo.Params.paper(**{name: 1})
    with pytest.raises(jvo.ParamsError, match=said):
        jvo.Params().replace(**{name: 1})
    with pytest.raises(jvo.ParamsError, match=said):
        jvo.Params.parse_field(name, "1")
    spec = study.StudySpec(scenarios=("circle2",), fixed=((name, 1),))
    with pytest.raises(jvo.ParamsError, match=said):
        spec.resolve()
    path = tmp_path / "old.toml"
    path.write_text(f"[planner]\n{name} = 1\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [1.0, 0.0]\n")
    with pytest.raises(jvo.ScenarioError) as err:
        jvo.scenarios.load(path)
    assert f"planner.{name}" in str(err.value) and said in str(err.value)


def test_params_groups_by_instance_mapping_rule_string_or_dotted_name(tmp_path):
    """`jvo.Neighbours` and `jvo.SolverOptions` are set whole, by a mapping of their fields
    (which in `replace` changes only those), by a rule string (neighbours), or field by field
    under dotted names, as scenario files (``[planner.solver]``) and ``--set`` write them."""
    base = jvo.Params(solver=jvo.SolverOptions(time_budget=60.0))
    assert jvo.Params(neighbours="knn").neighbours == jvo.Neighbours(rule="knn")
    assert jvo.Params.paper().neighbours == jvo.Neighbours(rule="all")
    p = base.replace(neighbours="knn", **{"neighbours.k": 3, "solver.node_limit": 9})
    assert p.neighbours == jvo.Neighbours(rule="knn", k=3)
    assert p.solver == jvo.SolverOptions(time_budget=60.0, node_limit=9)  # the rest kept
    assert base.replace(solver={"node_limit": 9}) == p.replace(neighbours=jvo.Neighbours())
    assert p.to_dict()["solver"]["node_limit"] == 9 and p.to_dict()["neighbours"]["rule"] == "knn"
    # The groups take part in equality and hashing: Params stays the one jit-static form.
    assert p != base and len({p, base, p.replace(neighbours="knn")}) == 2
    assert hash(p.formulation()) == hash(p.replace(W=p.W * 2).formulation())
    path = tmp_path / "groups.toml"
    path.write_text(
        "[planner]\nhorizon = 4\nsolver.time_budget = 60.0\n\n[planner.neighbours]\n"
        'rule = "radius"\nradius = 2.0\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [1.0, 0.0]\n'
    )
    scen = jvo.scenarios.load(path)
    q = scen.params(**{"solver.node_limit": 7})
    assert q.neighbours == jvo.Neighbours(rule="radius", radius=2.0)
    assert q.solver == jvo.SolverOptions(time_budget=60.0, node_limit=7)
    again = jvo.scenarios.load(jvo.scenarios.save(scen, tmp_path / "again.toml"))
    assert again.params() == scen.params()
    path.write_text("[planner.solver]\nbudget = 1\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [1.0, 0.0]\n")
    with pytest.raises(
        jvo.ScenarioError, match=r"planner.solver.budget: unknown key \(allowed: branch_by_step"
    ):
        jvo.scenarios.load(path)


def test_params_are_hashable_values_and_their_formulation_drops_the_noise():
    """`jvo.Params` is the one jit-static form: equal fields (matrices by value) give equal,
    equally hashed Params; any field change, a model's matrices included, gives another; and
    `formulation()` is the same for parameters that differ only in the noise W, P."""
    a, b = jvo.Params(horizon=7), jvo.Params(horizon=7, Q=[10.0, 10.0, 0.1, 0.1])
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != a.replace(u_max=9.0) and a != a.replace(Q=[10.0, 10.0, 0.2, 0.1])
    assert a != a.replace(model=jvo.models.double_integrator(0.04))
    noisy = a.replace(W=np.diag([4e-4, 4e-4, 4e-2, 4e-2]), P=[1e-5] * 4)
    assert noisy != a and noisy.formulation() == a.formulation() == a
    assert noisy.formulation().W.tolist() == a.W.tolist()
    assert pickle.loads(pickle.dumps(noisy)) == noisy
