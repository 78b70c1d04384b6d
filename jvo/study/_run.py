"""Running a study: plan the pending tasks, map them over an executor, store rows as they finish.

Executors (all give the same table: every run is deterministic from its seed, and a lockstep
batch gives bitwise the rows of separate runs, see `jvo.simulate.simulate_batch`):

- ``"inprocess"`` (default): the tasks one after the other in this process.
- ``"processes"``: a local pool of ``workers`` processes (spawn start method; one BLAS, OpenMP
  and XLA thread each). A lost worker process restarts the pool for the unfinished tasks.
- ``"dask"``: a Dask ``distributed`` cluster: a `LocalCluster` of ``workers`` single-threaded
  processes, or an existing scheduler by address (``tcp://host:8786``; its workers need this
  package installed). Tasks are retried on errors (``retries``) and rescheduled when a worker
  dies (Dask's ``distributed.scheduler.allowed-failures``).

Wall-clock solver limits (``Params.time_limit``) are the one source of run-to-run differences:
rows count the agent-steps stopped by it (``time_limited_steps``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import subprocess
import time
import uuid
from pathlib import Path

from ._grid import StudySpec
from ._store import ResultStore
from ._worker import _WORKER_ENV, init_worker, run_task

__all__ = ["EXECUTORS", "StudyResult", "code_version", "run_study"]

log = logging.getLogger(__name__)

EXECUTORS = ("inprocess", "processes", "dask")


def code_version() -> str:
    """``jvo`` version plus the source tree's git commit (``+dirty`` with local changes)."""
    from .. import __version__

    root = Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "jvo", "bnb"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return __version__
    return f"{__version__}+g{sha}{'.dirty' if dirty else ''}"


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """out: the study directory; table: every finished run (pyarrow Table, sorted by run id);
    n_new: runs finished by this call; n_skipped: runs found finished; wall_s: this call's time."""

    out: Path
    table: object
    n_new: int
    n_skipped: int
    wall_s: float


@contextlib.contextmanager
def _worker_env():
    """Worker processes inherit one-thread BLAS/OpenMP/XLA and float64 JAX from this environment."""
    old = {k: os.environ.get(k) for k in _WORKER_ENV}
    env = dict(_WORKER_ENV)
    if old["XLA_FLAGS"]:
        env["XLA_FLAGS"] = f"{old['XLA_FLAGS']} {env['XLA_FLAGS']}"
    os.environ.update(env)
    try:
        yield env
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _inprocess(payloads, **_):
    for p in payloads:
        yield run_task(p)


def _processes(payloads, workers: int, retries: int, **_):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pending = {p["task"].name: p for p in payloads}
    attempt = 0
    while pending:
        with _worker_env(), ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=init_worker,
        ) as pool:
            futures = [pool.submit(run_task, {**p, "configure_jax": True}) for p in pending.values()]
            try:
                for fut in as_completed(futures):
                    result = fut.result()
                    pending.pop(result["name"], None)
                    yield result
            except BrokenProcessPool:
                attempt += 1
                if attempt > retries:
                    raise
                log.warning("a worker process died; restarting the pool for %d tasks (retry %d/%d)",
                            len(pending), attempt, retries)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise


def _dask(payloads, workers: int | None, scheduler: str | None, retries: int, **_):
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        with _worker_env() as env:
            # dashboard on a free port: a second study (or any cluster on 8787) must not collide
            cluster = LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR, env=env)
        client = Client(cluster)
    try:
        token = uuid.uuid4().hex[:8]
        futures = [client.submit(run_task, {**p, "configure_jax": True}, pure=False,
                                 retries=retries, key=f"jvo-study-{p['task'].name}-{token}")
                   for p in payloads]
        for fut in as_completed(futures):
            result = fut.result()
            fut.release()
            yield result
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_study(spec: StudySpec, out, *, executor: str = "inprocess", workers: int | None = None,
              scheduler: str | None = None, trajectories: bool = False, progress: bool = True,
              retries: int = 2) -> StudyResult:
    """Run (or resume) a study into directory ``out``.

    Finished runs (their rows in ``out/parts``) are skipped; the rest run in lockstep batches of
    ``spec.batch_size`` and each finished batch is written atomically, so an interrupted study
    (Ctrl-C, kill -9, a lost worker) resumes with the same call and loses no finished run.

    Args:
        spec: the grid (`StudySpec`); out: the study directory.
        executor: one of `EXECUTORS` (see the module docstring); workers: processes (K);
            scheduler: address of an existing Dask scheduler (implies ``"dask"``).
        trajectories: also keep every run's `jvo.Run` under ``out/trajectories``.
        progress: a progress bar over runs (tqdm, with ETA) on stderr.
        retries: task retries (Dask) / pool restarts (processes) after failures.

    Returns:
        A `StudyResult`; ``out/runs.parquet`` holds the merged table.
    """
    if scheduler:
        executor = "dask"
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {EXECUTORS}.")
    if executor == "processes" and not workers:
        raise ValueError("the 'processes' executor needs workers >= 1.")
    t0 = time.perf_counter()
    store = ResultStore(out)
    version = code_version()
    store.create(spec.to_dict(), version)
    done = store.done()
    tasks = spec.tasks(done)
    n_total = spec.runs * len(spec.configs())
    n_todo = sum(len(t.run_indices) for t in tasks)
    built = {}
    payloads = []
    for task in tasks:
        if task.config not in built:
            built[task.config] = task.config.build()
        scen, params, steps = built[task.config]
        payloads.append({"task": task, "scenario": scen, "params": params, "steps": steps,
                         "code_version": version, "keep_runs": trajectories})
    log.info("study %s: %d runs, %d finished, %d to run in %d tasks (%s)", out, n_total,
             n_total - n_todo, n_todo, len(tasks), executor)
    bar = None
    if progress and n_todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_todo, unit="run", desc=f"study {Path(out).name}", smoothing=0.1)
    n_new = 0
    run = {"inprocess": _inprocess, "processes": _processes, "dask": _dask}[executor]
    try:
        for result in run(payloads, workers=workers, scheduler=scheduler, retries=retries):
            store.write_part(result["name"], result["rows"], result["runs"])
            n_new += len(result["rows"])
            if bar is not None:
                bar.update(len(result["rows"]))
    except KeyboardInterrupt:
        log.warning("interrupted: %d of %d runs finished; rerun the same command to resume",
                    len(done) + n_new, n_total)
        raise
    finally:
        if bar is not None:
            bar.close()
    store.write_merged()
    return StudyResult(out=Path(out), table=store.table(), n_new=n_new, n_skipped=n_total - n_todo,
                       wall_s=time.perf_counter() - t0)
