"""Study integrity: resumes never mix configurations, corrupt parts are redone, one writer."""

import contextlib
import json
import os
import re
import time

import pytest

import jvo.study._spec
from jvo import study
from jvo.cli import main

# A generous time budget: rows are compared bitwise, and a wall-clock stop would make them differ.
TINY = dict(
    scenarios=("circle2",),
    planners=("ours",),
    noise=(1.0,),
    runs=1,
    steps=6,
    fixed=(("horizon", 4), ("solver.time_budget", 60.0)),
    seed=7,
    batch_size=1,
)

PAIR = """
name = "pair"
duration = 1.0

[planner]
horizon = 4
solver.time_budget = 60.0

[[agents]]
start = [-1.0, 0.0]
goal = [GOAL, 0.0]

[[agents]]
start = [1.0, 0.5]
goal = [-1.0, 0.5]
"""


def comparable(table):
    """Rows without the wall-clock columns, sorted by run id."""
    rows = table.sort_by("run_id").to_pylist()
    return [{k: v for k, v in r.items() if k not in study.TIMING_COLUMNS} for r in rows]


def snapshot(out):
    """Every file's bytes under ``out`` but the lock file."""
    return {
        p.relative_to(out): p.read_bytes()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def assert_never_pooled(out, n_configurations):
    """The directory's summary has one group per (configuration, cell), each of one kind."""
    rows = study.load_table(out).to_pylist()
    summary = study.summarize_table(rows)
    assert len({s["study_config_id"] for s in summary}) == n_configurations
    for s in summary:
        group = [r for r in rows if r["config_id"] == s["config_id"]]
        assert s["runs"] == len(group)
        for key in ("study_config_id", "study_seed", "code_version"):
            assert len({r[key] for r in group}) == 1, key
    table = study.format_markdown(summary)
    assert all(s["study_config_id"] in table for s in summary)
    return summary


def test_resume_with_another_seed_is_refused_and_force_keeps_the_two_apart(tmp_path):
    out = tmp_path / "s"
    first = study.run_study(study.StudySpec(**TINY), out, progress=False)
    before = snapshot(out)
    other = study.StudySpec(**{**TINY, "seed": 8})
    with pytest.raises(study.StudyError, match=rf"study seed: 7 in {out}/study.json, 8 requested"):
        study.run_study(other, out, progress=False)
    assert snapshot(out) == before  # the refusal wrote nothing
    forced = study.run_study(other, out, progress=False, force=True)
    assert forced.n_new == 1 and forced.n_skipped == 0 and forced.study_config_id != first.study_config_id
    assert forced.table.column("study_seed").to_pylist() == [8]
    assert_never_pooled(out, 2)
    assert len(study.ResultStore(out).configurations()) == 2
    # both are recorded now: either resumes without --force, and more runs extend it
    again = study.run_study(study.StudySpec(**{**TINY, "runs": 2}), out, progress=False)
    assert again.study_config_id == first.study_config_id and again.n_skipped == 1 and again.n_new == 1
    assert comparable(again.table)[0] == comparable(first.table)[0]


def test_an_edited_scenario_file_is_refused_and_force_keeps_the_two_apart(tmp_path):
    path = tmp_path / "pair.toml"
    path.write_text(PAIR.replace("GOAL", "1.0"))
    spec = study.StudySpec(**{**TINY, "scenarios": (str(path),), "fixed": ()})
    out = tmp_path / "s"
    study.run_study(spec, out, progress=False)
    path.write_text(PAIR.replace("GOAL", "1.2"))  # same path, other contents
    with pytest.raises(study.StudyError, match=r"scenario .*pair\.toml \(sha256 of its file\): "):
        study.run_study(spec, out, progress=False)
    forced = study.run_study(spec, out, progress=False, force=True)
    assert forced.n_new == 1 and forced.n_skipped == 0
    summary = assert_never_pooled(out, 2)
    assert len(summary) == 2 and all(s["runs"] == 1 for s in summary)


def test_another_code_version_is_refused_and_force_keeps_the_two_apart(tmp_path, monkeypatch):
    out = tmp_path / "s"
    spec = study.StudySpec(**TINY)
    study.run_study(spec, out, progress=False)
    real = jvo.study._spec.code_version()
    assert real.startswith(f"{jvo.__version__}+src.")
    monkeypatch.setattr(jvo.study._spec, "code_version", lambda: "0.1.0+src.000000000000")
    with pytest.raises(
        study.StudyError, match=rf'code version: "{re.escape(real)}" in .*, "0\.1\.0\+src\.0{{12}}" requested'
    ):
        study.run_study(spec, out, progress=False)
    forced = study.run_study(spec, out, progress=False, force=True)
    assert forced.n_new == 1 and forced.table.column("code_version").to_pylist() == ["0.1.0+src.000000000000"]
    assert_never_pooled(out, 2)


def test_a_worker_running_other_code_refuses_the_task():
    resolved = study.StudySpec(**TINY).resolve()
    (cell,) = resolved.cells
    payload = {
        "task": resolved.tasks()[0],
        "scenario": cell.scenario,
        "params": cell.params,
        "steps": cell.steps,
        "code_version": "0.1.0+src.000000000000",
        "keep_runs": False,
    }
    with pytest.raises(
        study.StudyError,
        match=r"this worker runs jvo .*, the study was specified "
        r"with 0\.1\.0\+src\.0{12}: install the same jvo",
    ):
        study.run_task(payload)


def test_the_configuration_id_covers_resolved_params_defaults_included():
    spec = study.StudySpec(**TINY)
    a = spec.resolve()
    (cell,) = a.record["cells"]
    assert cell["resolved_params"]["solver"]["time_limit"] == jvo.Params().solver.time_limit  # a default
    assert cell["resolved_params"]["horizon"] == 4 and cell["resolved_steps"] == 6
    assert spec.resolve().id == a.id  # deterministic
    assert study.StudySpec(**{**TINY, "runs": 5, "batch_size": 3}).resolve().id == a.id
    b = json.loads(json.dumps(a.record))
    b["cells"][0]["resolved_params"]["tau"] = 0.1  # e.g. another default behind Params()
    (what,) = jvo.study._spec.differences(b, a.record, "OUT/study.json")
    assert what == "jvo.Params.tau: 0.1 in OUT/study.json, 0.05 requested"
    c = json.loads(json.dumps(a.record))
    c["cells"][0]["resolved_params"]["solver"]["time_limit"] = 2.0  # a group's field, by its dotted name
    (what,) = jvo.study._spec.differences(c, a.record, "OUT/study.json")
    assert what == "jvo.Params.solver.time_limit: 2.0 in OUT/study.json, 1.0 requested"
    # run ids derive from the configuration: another seed names other runs
    other = study.StudySpec(**{**TINY, "seed": 8})
    assert not set(spec.tasks()[0].run_ids) & set(other.tasks()[0].run_ids)


def test_corrupt_parts_are_quarantined_and_their_runs_redone(tmp_path, capsys):
    spec = study.StudySpec(**{**TINY, "runs": 4})
    reference = study.run_study(spec, tmp_path / "whole", progress=False)
    out = tmp_path / "s"
    study.run_study(spec, out, progress=False)
    parts = sorted((out / "parts").glob("*.parquet"))
    assert len(parts) == 4
    parts[0].write_bytes(b"")  # 0 bytes
    parts[1].write_bytes(parts[1].read_bytes()[:200])  # truncated
    parts[2].write_bytes(b"PAR1" + os.urandom(300) + b"PAR1")  # garbage
    with pytest.warns(study.StudyWarning, match="unreadable, skipped"):
        assert study.load_table(out).num_rows == 1  # the summary reads what it can
    with pytest.warns(study.StudyWarning, match="unreadable, skipped"):
        assert main(["study", "summary", str(out), "--no-figures"]) == 0
    assert "| circle2 | ours | 1W | horizon=4, solver.time_budget=60.0 | 1 |" in capsys.readouterr().out
    with pytest.warns(study.StudyWarning, match="moved to") as caught:
        resumed = study.run_study(spec, out, progress=False)
    assert len(caught) == 3
    assert resumed.n_skipped == 1 and resumed.n_new == 3
    assert sorted(p.name for p in (out / "quarantine").iterdir()) == sorted(p.name for p in parts[:3])
    assert comparable(resumed.table) == comparable(reference.table)
    assert comparable(study.load_table(out)) == comparable(reference.table)


def test_a_second_writer_is_refused_and_the_first_loses_nothing(tmp_path):
    out = tmp_path / "s"
    spec = study.StudySpec(**TINY)
    study.run_study(spec, out, progress=False)
    with study.ResultStore(out).lock():  # the first writer, still running
        mid_write = out / "parts" / f".x.parquet.{os.getpid()}-0123456789ab.tmp"
        mid_write.write_bytes(b"PAR1 half")
        before = snapshot(out)
        for second in (spec, study.StudySpec(**{**TINY, "runs": 2})):
            for force in (False, True):
                with pytest.raises(
                    study.StudyError, match=rf"{out} is in use by another study \(pid {os.getpid()}\)"
                ):
                    study.run_study(second, out, progress=False, force=force)
        assert snapshot(out) == before
    again = study.run_study(study.StudySpec(**{**TINY, "runs": 2}), out, progress=False)
    assert again.n_skipped == 1 and again.n_new == 1  # the lock went with its holder


def test_create_keeps_another_writers_temporary_files_and_removes_stale_ones(tmp_path):
    out = tmp_path / "s"
    (out / "parts").mkdir(parents=True)
    other = out / "parts" / f".a.parquet.{os.getppid()}-0123456789ab.tmp"  # being written
    other.write_bytes(b"PAR1 half")
    stale = out / "parts" / ".b.parquet.1-ba9876543210.tmp"  # a killed writer's, 2 h ago
    stale.write_bytes(b"PAR1 half")
    os.utime(stale, (time.time() - 7200, time.time() - 7200))
    store = study.ResultStore(out)
    store.create(study.StudySpec(**TINY).resolve().record)
    assert other.exists() and not stale.exists()
    assert [p.name for p in (out / "parts").iterdir()] == [other.name]


def test_writes_are_renamed_into_place_and_the_directory_fsynced(tmp_path, monkeypatch):
    synced = []
    monkeypatch.setattr(jvo.study._store, "_fsync_dir", synced.append)
    store = study.ResultStore(tmp_path / "s")
    store.parts.mkdir(parents=True)
    path = store.write_part("p", [{"run_id": "abc-00000"}])
    assert synced == [store.parts] and path.exists()
    assert [p.name for p in store.parts.iterdir()] == ["p.parquet"]  # no temporary left
    assert store.done() == {"abc-00000"}


def test_the_dask_dashboard_binds_to_localhost_unless_exposed(tmp_path, monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")
    seen = []

    class Stop(Exception):
        pass

    def cluster(**kwargs):
        seen.append(kwargs)
        raise Stop

    monkeypatch.setattr(distributed, "LocalCluster", cluster)
    with pytest.raises(Stop):
        study.run_study(study.StudySpec(**TINY), tmp_path / "a", executor="dask", workers=1, progress=False)
    assert seen[-1]["dashboard_address"] == "127.0.0.1:0" and seen[-1]["host"] == "127.0.0.1"
    with contextlib.suppress(Stop):  # the CLI may report it as an internal error instead
        main(
            [
                "study",
                "noise",
                "--scenario",
                "circle2",
                "--noise",
                "1",
                "--runs",
                "1",
                "--steps",
                "4",
                "--horizon",
                "4",
                "--workers",
                "1",
                "--dashboard-address",
                ":0",
                "--out",
                str(tmp_path / "b"),
                "--no-progress",
            ]
        )
    assert len(seen) == 2 and seen[-1]["dashboard_address"] == ":0"
    with contextlib.suppress(SystemExit):
        main(["study", "noise", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "tls://" in text and "must be trusted" in text and "--force" in text


def test_cli_refuses_another_seed_in_one_line_and_force_adds_a_configuration(tmp_path, capsys):
    out = tmp_path / "s"
    args = [
        "study",
        "noise",
        "--scenario",
        "circle2",
        "--noise",
        "1",
        "--runs",
        "1",
        "--steps",
        "4",
        "--horizon",
        "4",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    capsys.readouterr()
    assert main([*args, "--seed", "1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert f"study seed: 0 in {out}/study.json, 1 requested" in err and "--force" in err
    assert main([*args, "--seed", "1", "--force"]) == 0
    text = capsys.readouterr().out
    rows = [line for line in text.splitlines() if line.startswith("| circle2 |")]
    assert len(rows) == 2 and rows[0].split("|")[-2] != rows[1].split("|")[-2]
