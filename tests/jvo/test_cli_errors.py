"""Every door of the command line refuses a bad input the same way: exit status 2, one line on
stderr naming the flag or key, no traceback, and nothing planned (each case is refused up front)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bnb
import jvo
from jvo import cli

from .helpers import make_run

ROOT = Path(__file__).resolve().parents[2]

_AGENTS = """
[[agents]]
start = [0.0, 0.0]
goal = [1.0, 0.0]
"""
_TOML = {
    "ten.toml": '[planner]\nhorizon = "ten"\n' + _AGENTS,
    "true.toml": "[planner]\nhorizon = true\n" + _AGENTS,
    "far.toml": "[[agents]]\nstart = [1e300, 0.0]\ngoal = [1.0, 0.0]\n",
    "not_toml.toml": "this is = = not toml\n",
    "unknown_key.toml": "colour = 'red'\n" + _AGENTS,
    "bad_q.toml": "[planner]\nQ = [1, 2]\n" + _AGENTS,
}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict:
    """Paths of bad inputs: scenario files, run folders that hold no readable run, a plain file."""
    d = tmp_path_factory.mktemp("bad_inputs")
    for name, text in _TOML.items():
        (d / name).write_text(text)
    (d / "utf16.toml").write_text(_AGENTS, encoding="utf-16")
    (d / "a_file").write_text("not a folder\n")
    good = d / "good"
    good.mkdir()
    make_run(np.zeros((3, 2, 2)) + np.arange(2)[None, :, None]).save(good / "run.npz")
    contents = {
        "random": np.random.default_rng(0).bytes(400),
        "truncated": (good / "run.npz").read_bytes()[:300],
        "zero": b"",
        "text": b"PK\x03\x04 looks like a zip but is not\n",
    }
    for name, data in contents.items():
        (d / name).mkdir()
        (d / name / "run.npz").write_bytes(data)
    (d / "empty_dir").mkdir()
    (d / "study_no_parts").mkdir()
    (d / "study_no_parts" / "study.json").write_text("{}")
    return {"D": str(d)}


@pytest.fixture
def no_planning(monkeypatch):
    """Every case must be refused before a planner exists: building one fails the test at once,
    and the memory limit is the default whatever the environment says."""
    from jvo.baselines import comparison

    def refuse(*args, **kwargs):
        raise AssertionError("a planner was built: the input was not refused up front")

    monkeypatch.setattr(jvo.registry, "make_planner", refuse)
    monkeypatch.setattr(comparison, "make_planner", refuse)
    monkeypatch.delenv("JVO_MEMORY_LIMIT_GB", raising=False)


STUDY = [
    "study",
    "noise",
    "--scenario",
    "circle2",
    "--runs",
    "1",
    "--steps",
    "2",
    "--no-progress",
    "--out",
    "{D}/study",
]

# (argv with {D} for the folder of `files`, text that stderr must contain)
CASES = [
    # jvo run: flags
    (["run", "circle", "--horizon", "ten"], "--horizon"),
    (["run", "circle", "--horizon", "0"], "--horizon"),
    (["run", "circle", "--horizon", "-5"], "--horizon"),
    (["run", "circle", "--horizon", "true"], "--horizon"),
    (["run", "circle", "--horizon", "2.5"], "--horizon"),
    (["run", "circle", "--horizon", "2000"], "horizon N = 2000"),
    (["run", "circle", "--horizon", "100000"], "horizon N = 100000"),
    (["run", "circle", "--duration", "1e12"], "duration 1e+12 s"),
    (["run", "circle", "--duration", "0"], "--duration"),
    (["run", "circle", "--duration", "nan"], "--duration"),
    (["run", "circle", "--duration", "-1"], "--duration"),
    (["run", "circle", "--noise", "inf"], "--noise"),
    (["run", "circle", "--noise", "0"], "--noise"),
    (["run", "circle", "--noise", "nan"], "--noise"),
    (["run", "circle", "--epsilon", "0.1,0"], "--epsilon 0"),
    (["run", "circle", "--epsilon", "0.1,x"], "--epsilon"),
    (["run", "circle", "--epsilon", ","], "--epsilon"),
    (["run", "circle", "--delta", "abc"], "--delta"),
    (["run", "circle", "--delta", "0.7"], "--delta 0.7"),
    (["run", "circle", "--delta", "nan"], "--delta"),
    (["run", "circle", "--agents", "0"], "--agents"),
    (["run", "circle", "--agents", "x"], "--agents"),
    (["run", "circle", "--agents", "100000"], "100000 agents"),
    (["run", "circle", "--radius", "-1"], "--radius"),
    (["run", "circle", "--agent-radius", "0"], "--agent-radius"),
    (["run", "circle", "--seed", "-1"], "--seed"),
    (["run", "circle", "--seed", "x"], "--seed"),
    (["run", "circle", "--planner", "bogus"], "--planner"),
    (["run", "circle", "--neighbours", "some"], "--neighbours"),
    (["run", "circle", "--vo-horizon", "-1"], "--vo-horizon"),
    (["run", "circle", "--vo-inflation", "-0.1"], "--vo-inflation"),
    (["run", "circle", "--out", "{D}/a_file"], "--out"),
    (["run", "circle", "--steps", "0"], "--steps"),
    (["run", "nosuch"], "unknown scenario"),
    (["run"], "scenario"),
    # jvo run: scenario files
    (["run", "{D}/missing.toml"], "no such scenario file"),
    (["run", "{D}/ten.toml"], "horizon must be an integer >= 1, got 'ten'"),
    (["run", "{D}/true.toml"], "horizon must be an integer >= 1, got True"),
    (["run", "{D}/far.toml"], "agents[0].start"),
    (["run", "{D}/utf16.toml"], "UTF-8"),
    (["run", "{D}/not_toml.toml"], "not valid TOML"),
    (["run", "{D}/unknown_key.toml"], "colour"),
    (["run", "{D}/bad_q.toml"], "Q must be"),
    (["run", "{D}/ten.toml", "--agents", "3"], "--agents"),
    # jvo plot
    (["plot", "{D}/no_such_dir"], "not a folder"),
    (["plot", "{D}/empty_dir"], "no such run file"),
    (["plot", "{D}/random"], "random/run.npz"),
    (["plot", "{D}/truncated"], "truncated/run.npz"),
    (["plot", "{D}/zero"], "zero/run.npz"),
    (["plot", "{D}/text"], "text/run.npz"),
    (["plot", "{D}/good", "--agent", "5"], "--agent"),
    (["plot", "{D}/good", "--agent", "-1"], "--agent"),
    # jvo compare
    (["compare", "circle", "--seeds", "x"], "--seeds"),
    (["compare", "circle", "--seeds", "1,1"], "--seeds"),
    (["compare", "circle", "--seeds", "-1"], "--seeds"),
    (["compare", "circle", "--agents", "0"], "--agents"),
    (["compare", "circle", "--planners", "bogus"], "bogus"),
    (["compare", "circle", "--planners", "pbmpc:d_safe"], "key=value"),
    (["compare", "square"], "unknown scenario"),
    (["compare", "circle", "--out", "{D}/a_file"], "--out"),
    (["compare", "circle", "--agents", "2", "--agent", "9"], "--agent"),
    (["compare", "circle", "--horizon", "2000"], "horizon N = 2000"),
    (["compare", "circle", "--noise", "inf"], "--noise"),
    (["compare", "circle", "--delta", "0.5"], "--delta"),
    # jvo study noise
    ([*STUDY, "--set", "delta=abc"], "delta must be a number in (0, 0.5), got 'abc'"),
    ([*STUDY, "--set", "horizon=ten"], "horizon must be an integer >= 1, got 'ten'"),
    ([*STUDY, "--set", "horizon=true"], "horizon"),
    ([*STUDY, "--set", "Q=[10,10,0.1]"], "Q must be"),
    ([*STUDY, "--set", "Q=abc"], "Q must be a JSON list"),
    ([*STUDY, "--set", "bogus=1"], "unknown Params field 'bogus'"),
    ([*STUDY, "--set", "time_budget=1"], "jvo.Params.time_budget was moved: use `solver.time_budget`"),
    ([*STUDY, "--param", "k_nearest=2,3"], "jvo.Params.k_nearest was moved: use `neighbours.k`"),
    ([*STUDY, "--set", "solver.time_budget=0"], "solver.time_budget must be a positive finite number"),
    ([*STUDY, "--set", "neighbours.rule=some"], "neighbours.rule must be one of 'all'"),
    ([*STUDY, "--set", "delta"], "--set"),
    ([*STUDY, "--param", "delta=0.1,abc"], "--param"),
    ([*STUDY, "--param", "delta=0.1,0.1"], "repeated"),
    ([*STUDY, "--steps", "0"], "--steps"),
    ([*STUDY, "--runs", "0"], "--runs"),
    ([*STUDY, "--workers", "0", "--executor", "processes"], "--workers"),
    ([*STUDY, "--executor", "processes"], "--workers"),
    ([*STUDY, "--batch-size", "0"], "--batch-size"),
    ([*STUDY, "--retries", "-1"], "--retries"),
    ([*STUDY, "--seed", "x"], "--seed"),
    ([*STUDY, "--noise", "0,1"], "--noise"),
    ([*STUDY, "--noise", "inf"], "--noise"),
    ([*STUDY, "--out", "{D}/a_file"], "a_file"),
    ([*STUDY, "--scenario", "nosuch"], "unknown scenario 'nosuch'"),
    ([*STUDY, "--scenario", "{D}/missing.toml"], "missing.toml"),
    ([*STUDY, "--scenario", "{D}/utf16.toml"], "UTF-8"),
    ([*STUDY, "--horizon", "5000"], "horizon N = 5000"),
    ([*STUDY, "--set", "epsilon=0"], "epsilon"),
    # jvo study summary
    (["study", "summary", "{D}/no_such_dir"], "not a study directory"),
    (["study", "summary", "{D}/study_no_parts"], "no finished runs"),
    # top level
    (["bogus"], "bogus"),
    ([], "command"),
]


def test_at_least_forty_cases():
    assert len(CASES) >= 40


def _case_id(argv) -> str:
    return " ".join(["study noise …", *argv[len(STUDY) :]] if argv[: len(STUDY)] == STUDY else argv)


@pytest.mark.parametrize("argv, names", CASES, ids=[_case_id(a) for a, _ in CASES])
def test_bad_input_gives_one_line_and_exit_2(argv, names, files, capsys, no_planning):
    argv = [a.format(**files) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("jvo") and ": error: " in lines[0]
    assert names in lines[0], lines[0]


def test_bnb_and_jvo_errors_share_the_base_the_cli_reports(monkeypatch, capsys):
    assert issubclass(jvo.JvoError, bnb.InputError) and issubclass(bnb.BnBError, bnb.InputError)

    def raises(args):
        raise bnb.BnBError("const must be finite, got inf")

    monkeypatch.setattr(cli.plot, "cmd_plot", raises)
    assert cli.main(["plot", "somewhere"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == ["jvo plot: error: const must be finite, got inf"]
    assert cli.main(["-v", "plot", "somewhere"]) == 2  # -v: the traceback, then the line
    err = capsys.readouterr().err
    assert "Traceback" in err and err.splitlines()[-1] == "jvo plot: error: const must be finite, got inf"


def test_an_unexpected_error_is_one_line_with_status_1(monkeypatch, capsys):
    def bug(args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(cli.plot, "cmd_plot", bug)
    assert cli.main(["plot", "x"]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "internal error ZeroDivisionError" in err and "-v" in err


def test_set_parses_with_the_field_types_and_keeps_values_hashable():
    from jvo import study
    from jvo.cli.study import parse_assignment

    assert parse_assignment("Q=[10,10,0.1,0.1]", False) == ("Q", (10, 10, 0.1, 0.1))
    assert parse_assignment("horizon=8", False) == ("horizon", 8)
    assert parse_assignment("vo_horizon=none", False) == ("vo_horizon", None)
    assert parse_assignment("guide=false", False) == ("guide", False)
    assert parse_assignment("Q=[1,1,1,1],[2,2,2,2]", True) == ("Q", ((1, 1, 1, 1), (2, 2, 2, 2)))
    spec = study.StudySpec(scenarios=("circle2",), fixed=(("Q", (10, 10, 0.1, 0.1)),), runs=1)
    config = spec.configs()[0]
    hash(config)
    _, params, _ = config.build()
    np.testing.assert_array_equal(params.Q, np.diag([10, 10, 0.1, 0.1]))


def test_memory_limit_is_configurable(monkeypatch, capsys):
    monkeypatch.setenv("JVO_MEMORY_LIMIT_GB", "0.001")
    assert cli.main(["run", "circle", "--horizon", "30"]) == 2
    assert "above the limit of 0.001 GiB" in capsys.readouterr().err
    monkeypatch.setenv("JVO_MEMORY_LIMIT_GB", "lots")
    assert cli.main(["run", "circle"]) == 2
    assert "JVO_MEMORY_LIMIT_GB must be a positive number" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, names",
    [
        (["run", "circle", "--horizon", "0"], "--horizon"),
        (["plot", "{D}/random"], "run.npz"),
    ],
)
def test_end_to_end_exit_status_and_no_traceback(argv, names, files):
    argv = [a.format(**files) for a in argv]
    proc = subprocess.run(
        [sys.executable, "-m", "jvo.cli", *argv], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert proc.returncode == 2
    assert len(proc.stderr.splitlines()) == 1 and names in proc.stderr
    assert "Traceback" not in proc.stderr
