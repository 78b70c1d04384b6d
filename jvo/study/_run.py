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

Dask security: the LocalCluster listens on 127.0.0.1 only, its dashboard too
(``dashboard_address="127.0.0.1:0"``, a free port; ``":0"`` exposes it on every interface).
A scheduler given by address must be trusted: Dask pickles tasks and results, so whoever runs
or can reach the scheduler can run code in this process and on the workers. ``tcp://`` has no
encryption and no authentication; use ``tls://`` addresses with certificates, either a
``distributed.security.Security`` (``security=Security(tls_ca_file=..., tls_client_cert=...,
tls_client_key=..., require_encryption=True)``) or Dask's configuration
(``distributed.comm.tls.*``, ``distributed.comm.require-encryption``), which `Client` reads.

Resuming: ``out`` records the resolved specification (``jvo.study._spec``); a study resumed
with another one is refused, unless ``force``, which adds it as a new configuration beside the
old one. Unreadable parts are moved to ``out/quarantine`` and their runs redone.

Wall-clock solver limits (``Params.solver.time_limit``) are the one source of run-to-run differences:
rows count the agent-steps stopped by it (``time_limited_steps``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
import uuid
from pathlib import Path

from .._errors import ParamsError
from .._threads import environment
from ._spec import StudySpec
from ._store import ResultStore
from ._worker import WORKER_ENV, init_worker, run_task

__all__ = ["EXECUTORS", "StudyResult", "run_study"]

log = logging.getLogger(__name__)

EXECUTORS = ("inprocess", "processes", "dask")


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """What `run_study` returns.

    Attributes:
        out: the study directory.
        table: every finished run of this configuration (pyarrow Table, sorted by run id).
        n_new: runs finished by this call.
        n_skipped: runs found finished.
        wall_s: [s] this call's time.
        study_config_id: the study configuration id (`ResolvedSpec.id`).
    """

    out: Path
    table: object
    n_new: int
    n_skipped: int
    wall_s: float
    study_config_id: str


def _worker_env():
    """Worker processes inherit one-thread BLAS/OpenMP/XLA and float64 JAX from this environment."""
    return environment(WORKER_ENV)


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
        with (
            _worker_env(),
            ProcessPoolExecutor(
                max_workers=workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=init_worker,
            ) as pool,
        ):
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
                log.warning(
                    "a worker process died; restarting the pool for %d tasks (retry %d/%d)",
                    len(pending),
                    attempt,
                    retries,
                )
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise


def _dask(
    payloads, workers: int | None, scheduler: str | None, retries: int, dashboard_address: str, security, **_
):
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler, security=security)
    else:
        with _worker_env() as env:
            # port 0, a free port: a second study (or any cluster on 8787) must not collide
            cluster = LocalCluster(
                n_workers=workers or 1,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=dashboard_address,
                silence_logs=logging.ERROR,
                env=env,
                security=security,
            )
        client = Client(cluster, security=security)
        log.info("Dask dashboard: %s", client.dashboard_link)
    try:
        token = uuid.uuid4().hex[:8]
        futures = [
            client.submit(
                run_task,
                {**p, "configure_jax": True},
                pure=False,
                retries=retries,
                key=f"jvo-study-{p['task'].name}-{token}",
            )
            for p in payloads
        ]
        for fut in as_completed(futures):
            result = fut.result()
            fut.release()
            yield result
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_study(
    spec: StudySpec,
    out,
    *,
    executor: str = "inprocess",
    workers: int | None = None,
    scheduler: str | None = None,
    trajectories: bool = False,
    progress: bool = True,
    retries: int = 2,
    force: bool = False,
    dashboard_address: str = "127.0.0.1:0",
    security=None,
) -> StudyResult:
    """Run (or resume) a study into directory ``out``.

    Finished runs of the same resolved specification (their rows in ``out/parts``) are skipped;
    the rest run in lockstep batches of ``spec.batch_size`` and each finished batch is written
    atomically, so an interrupted study (Ctrl-C, kill -9, a lost worker) resumes with the same
    call and loses no finished run. ``runs`` may grow or shrink between calls; any other change
    (seed, grid, a scenario file's contents, resolved parameters, code version) is another
    specification (see the module docstring).

    Args:
        spec: the grid (`StudySpec`).
        out: the study directory.
        executor: one of `EXECUTORS` (see the module docstring).
        workers: processes (K).
        scheduler: address of an existing, trusted Dask scheduler (implies ``"dask"``).
        trajectories: also keep every run's `jvo.Run` under ``out/trajectories``.
        progress: a progress bar over runs (tqdm, with ETA) on stderr.
        retries: task retries (Dask) / pool restarts (processes) after failures.
        force: if ``out`` holds another specification, add this one as a new configuration
            beside it instead of refusing.
        dashboard_address: the LocalCluster's dashboard (``"127.0.0.1:0"``: this machine only,
            a free port; ``":0"``: every interface).
        security: a ``distributed.security.Security`` for TLS (None: Dask's configuration).

    Returns:
        A `StudyResult`; ``out/runs.parquet`` holds the merged table (every configuration).

    Raises:
        StudyError: ``out`` is in use by another study, or holds another specification and
            ``force`` is False.
    """
    if scheduler:
        executor = "dask"
    if executor not in EXECUTORS:
        raise ParamsError(f"unknown executor {executor!r}; choose one of {EXECUTORS}.")
    if executor == "processes" and not workers:
        raise ParamsError("the 'processes' executor needs workers >= 1.")
    t0 = time.perf_counter()
    resolved = spec.resolve()
    store = ResultStore(out)
    with store.lock():
        store.create(resolved.record, force=force)
        store.quarantine()
        done = store.done()
        tasks = resolved.tasks(done)
        n_new = _run_tasks(
            store,
            resolved,
            tasks,
            out,
            executor,
            workers=workers,
            scheduler=scheduler,
            trajectories=trajectories,
            progress=progress,
            retries=retries,
            dashboard_address=dashboard_address,
            security=security,
        )
        store.write_merged()
        table = store.table()
    import pyarrow.compute as pc

    table = table.filter(pc.equal(table.column("study_config_id"), resolved.id))
    n_skipped = spec.runs * len(resolved.cells) - sum(len(t.run_indices) for t in tasks)
    return StudyResult(
        out=Path(out),
        table=table,
        n_new=n_new,
        n_skipped=n_skipped,
        wall_s=time.perf_counter() - t0,
        study_config_id=resolved.id,
    )


def _run_tasks(store, resolved, tasks, out, executor, *, trajectories, progress, **kw) -> int:
    """Run ``tasks`` on ``executor``, writing each finished one; returns the runs finished."""
    cells = {cell.id: cell for cell in resolved.cells}
    n_total = resolved.spec.runs * len(resolved.cells)
    n_todo = sum(len(t.run_indices) for t in tasks)
    version = resolved.record["code_version"]
    payloads = []
    for task in tasks:
        cell = cells[task.config_id]
        payloads.append(
            {
                "task": task,
                "scenario": cell.scenario,
                "params": cell.params,
                "steps": cell.steps,
                "code_version": version,
                "keep_runs": trajectories,
            }
        )
    log.info(
        "study %s (configuration %s): %d runs, %d finished, %d to run in %d tasks (%s)",
        out,
        resolved.id,
        n_total,
        n_total - n_todo,
        n_todo,
        len(tasks),
        executor,
    )
    bar = None
    if progress and n_todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_todo, unit="run", desc=f"study {Path(out).name}", smoothing=0.1)
    n_new = 0
    run = {"inprocess": _inprocess, "processes": _processes, "dask": _dask}[executor]
    try:
        for result in run(payloads, **kw):
            store.write_part(result["name"], result["rows"], result["runs"])
            n_new += len(result["rows"])
            if bar is not None:
                bar.update(len(result["rows"]))
    except KeyboardInterrupt:
        log.warning(
            "interrupted: %d of %d runs finished; rerun the same command to resume",
            n_total - n_todo + n_new,
            n_total,
        )
        raise
    finally:
        if bar is not None:
            bar.close()
    return n_new
