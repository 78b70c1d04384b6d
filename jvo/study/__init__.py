"""Monte-Carlo closed-loop studies: grids of independent noisy runs, resumable, local or on Dask.

    spec = jvo.study.StudySpec(scenarios=("circle6",), planners=("ours",), noise=(0.25, 1, 4),
                               runs=100, seed=0)
    result = jvo.study.run_study(spec, "out/noise", executor="dask", workers=2)
    print(jvo.study.format_markdown(jvo.study.summarize_table(result.table)))

See `StudySpec` (the grid and the seeds), `run_study` (executors, resuming) and the result
store layout in ``jvo.study._store``. The CLI is ``jvo study noise …`` / ``jvo study summary DIR``.

Integrity: a study directory records its full specification (`ResolvedSpec`: the seed, the
grid, each scenario's SHA-256, every configuration's resolved `jvo.Params`, the code version).
Resuming it with another one raises `StudyError` saying what differs, unless ``force=True``
(``--force``) adds it as a new configuration beside the old one; run ids, and so the summary's
groups, are per configuration. One writer at a time (``DIR/.lock``); unreadable parts are
quarantined (`StudyWarning`) and their runs redone.

Security: a local Dask cluster and its dashboard listen on 127.0.0.1 only. A scheduler given
by address must be trusted: Dask unpickles tasks and results, so whoever controls the scheduler
can run code in the study's process and on its workers. Plain ``tcp://`` has no encryption and
no authentication; use ``tls://`` with a ``distributed.security.Security`` (``run_study``'s
``security``) or Dask's ``distributed.comm.tls.*`` configuration.
"""

from .._errors import StudyError as StudyError
from .._errors import StudyWarning as StudyWarning
from ._grid import Config as Config
from ._grid import Task as Task
from ._grid import resolve_scenario as resolve_scenario
from ._grid import run_seed as run_seed
from ._run import EXECUTORS as EXECUTORS
from ._run import StudyResult as StudyResult
from ._run import run_study as run_study
from ._spec import Cell as Cell
from ._spec import ResolvedSpec as ResolvedSpec
from ._spec import StudySpec as StudySpec
from ._spec import code_version as code_version
from ._store import ResultStore as ResultStore
from ._summary import format_markdown as format_markdown
from ._summary import plot_min_distance as plot_min_distance
from ._summary import plot_success as plot_success
from ._summary import summarize_table as summarize_table
from ._worker import COLUMNS as COLUMNS
from ._worker import TIMING_COLUMNS as TIMING_COLUMNS
from ._worker import run_task as run_task


def load_table(out):
    """The result table (pyarrow) of study directory ``out``: every finished run of every
    configuration (unreadable parts skipped with a `StudyWarning`)."""
    return ResultStore(out).table()


__all__ = [
    "COLUMNS",
    "EXECUTORS",
    "TIMING_COLUMNS",
    "Cell",
    "Config",
    "ResolvedSpec",
    "ResultStore",
    "StudyError",
    "StudyResult",
    "StudySpec",
    "StudyWarning",
    "Task",
    "code_version",
    "format_markdown",
    "load_table",
    "plot_min_distance",
    "plot_success",
    "resolve_scenario",
    "run_seed",
    "run_study",
    "run_task",
    "summarize_table",
]
