"""The command line: `jvo run circle` writes the run, metrics.json and figures; `jvo plot` redraws."""

import json

import bnb
import jvo
from jvo.cli import main

DESIGN_KEYS = {
    "safe",
    "reached",
    "success",
    "min_distance",
    "min_obstacle_clearance",
    "mean_squared_jerk",
    "soft_steps",
    "solve_time_ms",
}


def test_run_circle_writes_outputs_and_plot_redraws(tmp_path, capsys):
    out = tmp_path / "c2"
    rc = main(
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
            "0.5",
            "--seed",
            "3",
            "--out",
            str(out),
            "--dump-problems",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "min distance" in text and str(out) in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert DESIGN_KEYS <= metrics.keys()
    assert set(metrics["solve_time_ms"]) == {"median", "p90", "max"}
    run = jvo.Run.load(out / "run.npz")
    assert run.n_steps == 10 and run.info["seed"] == 3
    for name in ("trajectories", "snapshots", "velocity", "input", "solve_times"):
        assert (out / f"{name}.png").stat().st_size > 1000
    dumps = sorted((out / "problems").glob("*.npz"))
    assert len(dumps) == 2 * 10
    assert isinstance(bnb.DisjunctiveQP.load(dumps[0]), bnb.DisjunctiveQP)
    (out / "trajectories.png").unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "trajectories.png").exists()


def test_run_reports_library_errors_in_one_line(tmp_path, capsys):
    rc = main(
        [
            "run",
            "circle",
            "--agents",
            "2",
            "--delta",
            "0.7",
            "--duration",
            "0.1",
            "--out",
            str(tmp_path / "x"),
            "--no-figures",
        ]
    )
    assert rc == 2
    assert "delta must be a number in (0, 0.5)" in capsys.readouterr().err


def test_run_scenario_file_and_epsilon_sweep(tmp_path, capsys):
    from pathlib import Path

    corridor = Path(__file__).resolve().parents[2] / "scenarios" / "corridor.toml"
    out = tmp_path / "sweep"
    rc = main(
        [
            "run",
            str(corridor),
            "--epsilon",
            "0.1,0.001",
            "--duration",
            "0.3",
            "--horizon",
            "8",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    table = (out / "epsilon_sweep.md").read_text()
    assert "| 0.1 |" in table and "| 0.001 |" in table
    assert (out / "paths.png").stat().st_size > 1000
    for eps in ("0.1", "0.001"):
        m = json.loads((out / f"epsilon_{eps}" / "metrics.json").read_text())
        assert len(m["obstacle_clearances"]) == 2 and len(m["path_length_m"]) == 1
        run = jvo.Run.load(out / f"epsilon_{eps}" / "run.npz")
        assert run.info["params"]["epsilon"] == float(eps) and run.info["params"]["horizon"] == 8
    capsys.readouterr()
    assert main(["run", str(corridor), "--agents", "3"]) == 2
    assert "--agents applies to 'circle' and 'random' only" in capsys.readouterr().err
    assert main(["run", str(corridor), "--epsilon", "0.1,x"]) == 2
    assert "comma-separated" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_run_named_scenarios(tmp_path):
    for name, extra in (("corridor", []), ("random", ["--agents", "3"])):
        out = tmp_path / name
        assert (
            main(
                [
                    "run",
                    name,
                    *extra,
                    "--duration",
                    "0.2",
                    "--horizon",
                    "5",
                    "--out",
                    str(out),
                    "--no-figures",
                ]
            )
            == 0
        )
        run = jvo.Run.load(out / "run.npz")
        assert run.n_steps == 4 and run.info["scenario"].startswith(name)
