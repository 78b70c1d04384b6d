"""The package's exception classes.

`JvoError` derives from `bnb.InputError`, the base `bnb.BnBError` shares (jvo builds on bnb, and
bnb imports nothing of jvo): ``except bnb.InputError`` catches every error either package raises
on purpose, which is what the command line reports in one line.
"""

from bnb import InputError


class JvoError(InputError):
    """Base class of every error jvo raises on purpose."""


class ParamsError(JvoError, ValueError):
    """Invalid planner parameters (see `jvo.Params`)."""


class ScenarioError(JvoError, ValueError):
    """An invalid scenario: shapes, overlapping starts, goals inside obstacles, bad files."""


class StateError(JvoError, ValueError):
    """Team states that cannot be planned for (wrong shape, NaN or inf)."""


class ResourceError(JvoError, ValueError):
    """A run too large to attempt: its memory estimate exceeds the limit (see `jvo.limits`)."""


class DataFileError(JvoError, ValueError):
    """A saved file (a `jvo.Run`'s ``.npz``) that is missing, truncated or not in jvo's format."""


class SimulationError(JvoError, RuntimeError):
    """The closed loop cannot go on: a planner returned non-finite inputs for an agent."""


class StudyError(JvoError, RuntimeError):
    """A study directory that cannot be used as asked: another specification, another writer."""


class StudyWarning(UserWarning):
    """A study directory's problem that a study works around (an unreadable part, quarantined)."""


class WorkerError(JvoError, RuntimeError):
    """A worker process of a `jvo.parallel.SolvePool` died, or the pool is closed."""
