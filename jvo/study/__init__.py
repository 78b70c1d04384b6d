"""Monte-Carlo closed-loop studies: grids of independent noisy runs, resumable, local or on Dask.

    spec = jvo.study.StudySpec(scenarios=("circle6",), planners=("ours",), noise=(0.25, 1, 4),
                               runs=100, seed=0)
    result = jvo.study.run_study(spec, "out/noise", executor="dask", workers=2)
    print(jvo.study.format_markdown(jvo.study.summarize_table(result.table)))

See `StudySpec` (the grid and the seeds), `run_study` (executors, resuming) and the result
store layout in ``jvo.study._store``. The CLI is ``jvo study noise …`` / ``jvo study summary DIR``.
"""

from ._grid import Config as Config
from ._grid import StudySpec as StudySpec
from ._grid import Task as Task
from ._grid import resolve_scenario as resolve_scenario
from ._grid import run_seed as run_seed
from ._run import EXECUTORS as EXECUTORS
from ._run import StudyResult as StudyResult
from ._run import code_version as code_version
from ._run import run_study as run_study
from ._store import ResultStore as ResultStore
from ._summary import format_markdown as format_markdown
from ._summary import plot_min_distance as plot_min_distance
from ._summary import plot_success as plot_success
from ._summary import summarize_table as summarize_table
from ._worker import COLUMNS as COLUMNS
from ._worker import TIMING_COLUMNS as TIMING_COLUMNS
from ._worker import run_task as run_task


def load_table(out):
    """The result table (pyarrow) of study directory ``out``: every finished run."""
    return ResultStore(out).table()


__all__ = [
    "COLUMNS", "EXECUTORS", "TIMING_COLUMNS", "Config", "ResultStore", "StudyResult", "StudySpec",
    "Task", "code_version", "format_markdown", "load_table", "plot_min_distance", "plot_success",
    "resolve_scenario", "run_seed", "run_study", "run_task", "summarize_table",
]
