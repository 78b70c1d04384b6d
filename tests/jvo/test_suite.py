"""The scenario suite ``scenarios/suite``: files, their generator and the suite bench."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import jvo
from jvo import obstacles as obs

ROOT = Path(__file__).resolve().parents[2]
SUITE = ROOT / "scenarios" / "suite"
FILES = sorted(SUITE.glob("*.toml"))
REQUIRED = (
    "streams_perpendicular",
    "streams_oblique",
    "random_crossing_a",
    "random_crossing_b",
    "mixed_radii",
    "rotated_goals",
    "blocks_swap",
    "blocks_swap_tight",
    "door",
    "bottleneck",
    "corner_starts",
    "swap50",
    "swap100",
)
WITH_OBSTACLES = ("blocks_swap", "blocks_swap_tight", "door", "bottleneck", "corner_starts")


def _bench(name: str):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_suite_has_the_required_scenes():
    stems = {p.stem for p in FILES}
    assert len(FILES) >= 12
    assert set(REQUIRED) <= stems, sorted(set(REQUIRED) - stems)


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_suite_file_loads(path):
    scen = jvo.scenarios.load(path)
    assert scen.name == path.stem and len(scen.description) > 40
    assert scen.params().horizon == 20
    assert 6.0 <= scen.duration <= 12.0
    assert bool(scen.obstacles) == (path.stem in WITH_OBSTACLES)


def test_large_scenes_have_50_and_100_agents():
    assert jvo.scenarios.load(SUITE / "swap50.toml").n_agents == 50
    assert jvo.scenarios.load(SUITE / "swap100.toml").n_agents == 100


def test_corner_starts_are_close_to_a_vertex():
    scen = jvo.scenarios.load(SUITE / "corner_starts.toml")
    verts = np.concatenate(scen.obstacles)
    to_vertex = np.linalg.norm(scen.starts[:, None] - verts[None], axis=-1).min(axis=1) - scen.radii
    to_polygon = np.min([obs.signed_distance(scen.starts, p) for p in scen.obstacles], axis=0) - scen.radii
    assert np.all((to_vertex >= 0.05 - 1e-9) & (to_vertex <= 0.15 + 1e-9)), to_vertex
    np.testing.assert_allclose(to_polygon, to_vertex, atol=1e-3)  # the vertex is the nearest point


def test_mixed_radii_has_per_agent_radii_and_bounds():
    scen = jvo.scenarios.load(SUITE / "mixed_radii.toml")
    assert scen.radii.min() == pytest.approx(0.1) and scen.radii.max() == pytest.approx(0.4)
    assert scen.v_max is not None and scen.u_max is not None and np.ptp(scen.v_max) > 0


def test_make_suite_is_deterministic(tmp_path):
    make_suite = _bench("make_suite")
    assert make_suite.main(["--out", str(tmp_path)]) == 0
    fresh = {p.name: p.read_text() for p in tmp_path.glob("*.toml")}
    committed = {p.name: p.read_text() for p in FILES}
    assert fresh == committed


def test_suite_bench_small_runs_end_to_end(tmp_path, capsys):
    suite = _bench("suite")
    assert suite.main(["--small", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "suite.md").read_text()
    assert "jvo " in md and "--small" in md
    for scene in suite.SMALL_SCENES:
        for planner in ("ours", "orca", "pbmpc"):
            assert f"| {scene} | {planner} |" in md
    assert "n/a (no obstacles support)" in md  # PB-MPC on the obstacle scene
    data = json.loads((tmp_path / "suite.json").read_text())
    runs = {(r["scene"], r["planner"]): r for r in data["runs"]}
    assert len(runs) == 6 and runs[("corner_starts", "pbmpc")]["status"] == "n/a"
    for r in runs.values():  # a planner that raises is the planner's bug: its row says so
        assert r["status"] == "n/a" or r["steps"] == 40
        if r["status"] == "ok":
            assert r["summary"]["n_steps"] == 40 and len(r["unsafe_agents"]) == r["n_agents"]


def test_suite_bench_reports_a_failing_run_and_goes_on(tmp_path, monkeypatch):
    suite = _bench("suite")
    real = suite.jvo.simulate

    def flaky(scen, planner, steps, **kw):
        if planner.name == "orca":
            raise RuntimeError("boom")
        return real(scen, planner, steps, **kw)

    monkeypatch.setattr(suite.jvo, "simulate", flaky)
    argv = [
        "--scenes",
        "streams_perpendicular",
        "--planners",
        "orca,ours",
        "--seeds",
        "0",
        "--steps",
        "3",
        "--out",
        str(tmp_path),
    ]
    assert suite.main(argv) == 0
    md = (tmp_path / "suite.md").read_text()
    assert "RuntimeError: boom" in md and "| streams_perpendicular | ours | 10 | 1 |" in md


def test_save_failing_keeps_only_the_runs_with_a_collision(tmp_path, monkeypatch):
    """`--save-failing`: a run whose continuous check finds an overlapping pair is written, a
    clean one is not (the check is made to fail for seed 1 only)."""
    import dataclasses

    suite = _bench("suite")
    real = suite.metrics.pairwise_min_distance
    calls = []

    def one_collision(states, radii, tau):
        out = real(states, radii, tau)
        calls.append(out)
        if len(calls) == 2:  # the second run (seed 1): a pair 1 cm deep
            gaps = out.gaps.copy()
            gaps[0, 1] = gaps[1, 0] = -0.01
            out = dataclasses.replace(out, gap=-0.01, gap_pair=(0, 1), gaps=gaps)
        return out

    monkeypatch.setattr(suite.metrics, "pairwise_min_distance", one_collision)
    argv = ["--scenes", "streams_perpendicular", "--planners", "ours", "--seeds", "0,1", "--steps", "3"]
    assert suite.main([*argv, "--save-failing", "--out", str(tmp_path)]) == 0
    saved = sorted(p.name for p in (tmp_path / "runs" / "streams_perpendicular").iterdir())
    assert saved == ["ours-s1.npz"]
    data = json.loads((tmp_path / "suite.json").read_text())
    by_seed = {r["seed"]: r for r in data["runs"]}
    assert by_seed[1]["colliding_pairs"] == 1 and by_seed[1]["saved_run"].endswith("ours-s1.npz")
    assert by_seed[0]["colliding_pairs"] == 0 and "saved_run" not in by_seed[0]
    # one of two runs collided: the Wilson 95 % interval of 1/2 is 9.5–90.5 % (closed form)
    assert "| 1 / 0 | 1/2 (9.5–90.5 %) |" in (tmp_path / "suite.md").read_text()
