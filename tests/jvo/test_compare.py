"""`jvo compare` and `jvo.baselines.compare`: same scenario and noise for every planner, one table."""

import json

import numpy as np
import pytest

import jvo
from jvo.baselines import comparison
from jvo.cli import main


def test_parse_spec():
    assert comparison.parse_spec("vo") == ("vo", {})
    assert comparison.parse_spec("pbmpc:d_safe=0.5;chance=True") == ("pbmpc", {"d_safe": 0.5, "chance": True})
    assert comparison.parse_spec("vo:speed=disc") == ("vo", {"speed": "disc"})
    with pytest.raises(jvo.ParamsError, match="unknown planner"):
        comparison.parse_spec("rrt")
    with pytest.raises(jvo.ParamsError, match="key=value"):
        comparison.parse_spec("vo:inflation")


def test_compare_runs_every_planner_on_the_same_noise():
    scen = jvo.scenarios.antipodal_circle(2, 1.5, 0.2, duration=0.3)
    params = jvo.Params(horizon=5)
    result = comparison.compare(scen, ["vo", "orca", "pbmpc:d_safe=0.5"], params, seeds=(3, 4))
    assert result.labels == ("vo", "orca", "pbmpc:d_safe=0.5") and result.seeds == (3, 4)
    a, b = result.runs["vo"][0], result.runs["orca"][0]
    # the observation noise is the same for every planner: equal at step 0 (same start)
    np.testing.assert_array_equal(a.observed[0], b.observed[0])
    assert a.info["seed"] == 3 and result.runs["vo"][1].info["seed"] == 4
    rows = comparison.table_rows(result)
    assert [r["planner"] for r in rows] == list(result.labels)
    assert rows[0]["msj_commands_tracked"] is not None and rows[2]["msj_commands_raw"] is None
    text = comparison.table_markdown(result)
    assert text.count("\n") == 2 + 3 and "| pbmpc:d_safe=0.5 |" in text
    with pytest.raises(jvo.ParamsError, match="distinct"):
        comparison.compare(scen, ["vo", "vo"], params)


def test_compare_command_writes_table_runs_and_figures(tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = main(
        [
            "compare",
            "circle",
            "--agents",
            "2",
            "--radius",
            "1.5",
            "--horizon",
            "5",
            "--duration",
            "0.3",
            "--planners",
            "ours,vo,pbmpc,orca",
            "--seeds",
            "0",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    assert "| orca |" in capsys.readouterr().out
    table = json.loads((out / "table.json").read_text())
    assert [r["planner"] for r in table["rows"]] == ["ours", "vo", "pbmpc", "orca"]
    assert (out / "table.md").read_text().startswith("circle2")
    for name in ("ours", "vo", "pbmpc", "orca"):
        run = jvo.Run.load(out / name / "seed0" / "run.npz")
        assert run.n_steps == 6 and run.info["planner"] == name
        assert "safe" in json.loads((out / name / "seed0" / "metrics.json").read_text())
    for fig in ("trajectories", "velocity", "input", "solve_times"):
        assert (out / f"compare_{fig}.png").stat().st_size > 1000


def test_run_accepts_every_baseline(tmp_path):
    for name in ("vo", "pbmpc", "orca"):
        out = tmp_path / name
        assert (
            main(
                [
                    "run",
                    "circle",
                    "--agents",
                    "2",
                    "--radius",
                    "1.5",
                    "--horizon",
                    "5",
                    "--duration",
                    "0.2",
                    "--planner",
                    name,
                    "--out",
                    str(out),
                    "--no-figures",
                ]
            )
            == 0
        )
        assert json.loads((out / "metrics.json").read_text())["n_steps"] == 4
