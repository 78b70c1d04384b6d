"""Studies: deterministic grids, resuming after kill -9, Dask == in-process, the CLI."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from jvo import study
from jvo.cli import main

ROOT = Path(__file__).resolve().parents[2]

# A generous time budget: rows are compared bitwise, and a wall-clock stop would make them differ.
TINY = dict(
    scenarios=("circle2",),
    planners=("ours",),
    noise=(1.0, 4.0),
    runs=3,
    steps=12,
    fixed=(("horizon", 6), ("solver.time_budget", 60.0)),
    seed=7,
)


def comparable(table):
    """Rows without the wall-clock columns, sorted by run id."""
    rows = table.sort_by("run_id").to_pylist()
    return [{k: v for k, v in r.items() if k not in study.TIMING_COLUMNS} for r in rows]


def test_grid_seeds_are_deterministic_and_common_to_planners():
    spec = study.StudySpec(
        scenarios=("circle2",),
        planners=("ours", "pbmpc"),
        noise=(1.0, 4.0),
        grid=(("delta", (0.05, 0.1)),),
        runs=5,
        batch_size=2,
    )
    configs = spec.configs()
    assert len(configs) == 2 * 2 * 2 and len({c.id for c in configs}) == 8
    a, b = (c for c in configs if c.noise == 1.0 and dict(c.params)["delta"] == 0.05)
    assert a.planner != b.planner
    assert [study.run_seed(7, a, r) for r in range(5)] == [study.run_seed(7, b, r) for r in range(5)]
    assert study.run_seed(7, a, 0) != study.run_seed(8, a, 0)
    tasks = spec.tasks()
    assert sum(len(t.run_indices) for t in tasks) == 40
    assert [t.config for t in tasks[:8]] == configs  # round-robin over the configurations
    done = set(tasks[0].run_ids)
    assert sum(len(t.run_indices) for t in spec.tasks(done)) == 38


def test_inprocess_study_writes_rows_and_skips_finished_runs(tmp_path):
    spec = study.StudySpec(**TINY, batch_size=2)
    res = study.run_study(spec, tmp_path / "s", progress=False)
    assert res.n_new == 6 and res.table.num_rows == 6
    assert res.table.column_names == list(study.COLUMNS)
    merged = pq.read_table(tmp_path / "s" / "runs.parquet")
    assert comparable(merged) == comparable(res.table)
    again = study.run_study(spec, tmp_path / "s", progress=False)
    assert again.n_new == 0 and again.n_skipped == 6
    # lockstep batches give exactly the rows of runs made one at a time
    single = study.run_study(study.StudySpec(**TINY, batch_size=1), tmp_path / "one", progress=False)
    assert comparable(single.table) == comparable(res.table)
    for r in res.table.to_pylist():  # the applied step's slack is part of the horizon's
        assert r["max_first_step_slack"] is not None and 0 <= r["max_first_step_slack"] <= r["max_slack"]
        assert r["n_deadlocked"] is not None and 0 <= r["n_deadlocked"] <= r["n_agents"]
    summary = study.summarize_table(res.table)
    assert len(summary) == 2 and all(s["runs"] == 3 for s in summary)
    for s in summary:
        stuck = [r["n_deadlocked"] > 0 for r in res.table.to_pylist() if r["noise"] == s["noise"]]
        assert s["deadlocked_runs"] == sum(stuck) and s["deadlocked_rate"] == sum(stuck) / 3
    assert "deadlocked runs" in study.format_markdown(summary)
    assert all(0 <= s["success_low"] <= s["success"] <= s["success_high"] <= 1 for s in summary)


def test_parts_written_before_a_column_existed_read_as_nulls(tmp_path):
    spec = study.StudySpec(**{**TINY, "noise": (1.0,), "runs": 2}, batch_size=2)
    out = tmp_path / "s"
    study.run_study(spec, out, progress=False)
    (part,) = (out / "parts").glob("*.parquet")
    old = pq.read_table(part)
    added = ["max_first_step_slack", "n_deadlocked"]
    pq.write_table(old.drop_columns(added), part)  # an older study's part
    table = study.ResultStore(out).table()
    assert table.column_names == list(study.COLUMNS)
    assert all(table.column(c).null_count == 2 for c in added)
    assert table.drop_columns(added).equals(old.drop_columns(added))
    (s,) = study.summarize_table(table)
    assert s["first_step_slack_max"] is None and s["runs"] == 2
    assert s["deadlocked_runs"] is None and s["deadlocked_rate"] is None
    assert "| – |" in study.format_markdown([s])


SCRIPT = textwrap.dedent("""
    import sys
    import jax
    jax.config.update("jax_enable_x64", True)
    from jvo import study
    spec = study.StudySpec(scenarios=("circle2",), planners=("ours",), noise=(1.0,), runs=int(sys.argv[2]),
                           steps=40, fixed=(("horizon", 6), ("solver.time_budget", 60.0)), seed=3,
                           batch_size=1)
    study.run_study(spec, sys.argv[1], progress=False)
""")


def test_resume_after_kill_gives_the_rows_of_an_uninterrupted_study(tmp_path):
    runs = 8
    script = tmp_path / "study.py"
    script.write_text(SCRIPT)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, str(script), str(out), str(runs)], cwd=ROOT)
    deadline = time.monotonic() + 240
    parts = out / "parts"
    while time.monotonic() < deadline and proc.poll() is None:
        if parts.exists() and len(list(parts.glob("*.parquet"))) >= 2:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    n_parts = len(list(parts.glob("*.parquet")))
    assert 2 <= n_parts < runs, f"the study was not interrupted mid-way ({n_parts} parts)"
    torn = parts / ".torn.parquet.123-0a1b2c.tmp"  # a write cut by a kill over an hour ago
    torn.write_bytes(b"PAR1 half a write")
    os.utime(torn, (time.time() - 7200, time.time() - 7200))
    spec = study.StudySpec(
        scenarios=("circle2",),
        planners=("ours",),
        noise=(1.0,),
        runs=runs,
        steps=40,
        fixed=(("horizon", 6), ("solver.time_budget", 60.0)),
        seed=3,
        batch_size=1,
    )
    resumed = study.run_study(spec, out, progress=False)
    assert resumed.n_skipped == n_parts and resumed.n_new == runs - n_parts
    assert not torn.exists()  # stale temporary files go; recent ones may be another writer's
    reference = study.run_study(spec, tmp_path / "whole", progress=False)
    assert comparable(resumed.table) == comparable(reference.table)


def test_dask_local_cluster_gives_the_in_process_table(tmp_path):
    pytest.importorskip("distributed")
    spec = study.StudySpec(**{**TINY, "noise": (1.0,)}, batch_size=1)
    inproc = study.run_study(spec, tmp_path / "a", progress=False)
    # another cluster's dashboard on Dask's default port must not stop the study (it did: the
    # "port in use" warning is an error under pytest, and the study's dashboard is not needed)
    import socket

    busy = socket.socket()
    try:
        busy.bind(("127.0.0.1", 8787))
        busy.listen()
    except OSError:
        pass  # already taken, which is the case under test anyway
    try:
        dask = study.run_study(spec, tmp_path / "b", executor="dask", workers=2, progress=False)
    finally:
        busy.close()
    assert dask.n_new == 3
    assert comparable(dask.table) == comparable(inproc.table)


def test_dask_study_survives_a_worker_killed_mid_task(tmp_path):
    distributed = pytest.importorskip("distributed")

    class KillFirstExecuting(distributed.WorkerPlugin):
        """The first worker to start executing a study task kills itself with SIGKILL."""

        def __init__(self, marker):
            self.marker = str(marker)

        def transition(self, key, start, finish, **kwargs):
            if finish == "executing" and str(key).startswith("jvo-study-"):
                try:  # one kill in the whole cluster: the first to create the marker
                    os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    return
                os.kill(os.getpid(), signal.SIGKILL)

    spec = study.StudySpec(**{**TINY, "noise": (1.0,)}, batch_size=1)
    marker = tmp_path / "killed"
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        client.register_plugin(KillFirstExecuting(marker), name="kill-first")
        pids = set(client.run(os.getpid).values())
        dask = study.run_study(spec, tmp_path / "b", scheduler=cluster.scheduler_address, progress=False)
        after = set(client.run(os.getpid).values())
    assert marker.exists(), "no worker was killed: the test did not test worker loss"
    assert after != pids  # the nanny replaced the killed worker
    assert dask.n_new == 3
    inproc = study.run_study(spec, tmp_path / "a", progress=False)
    assert comparable(dask.table) == comparable(inproc.table)


def test_cli_study_noise_and_summary(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(
        [
            "study",
            "noise",
            "--scenario",
            "circle2",
            "--noise",
            "1",
            "--runs",
            "2",
            "--steps",
            "8",
            "--horizon",
            "5",
            "--param",
            "delta=0.05,0.1",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "4 runs done" in text and "| circle2 | ours | 1W | delta=0.05, horizon=5 | 2 |" in text
    assert main(["study", "summary", str(out)]) == 0
    assert (out / "success_rate.png").stat().st_size > 1000 and (out / "summary.md").exists()
    assert main(["study", "summary", str(tmp_path / "nothing")]) == 2
    table = study.load_table(out)
    assert np.all(np.array(table.column("steps").to_pylist()) == 8)
