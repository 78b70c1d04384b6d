"""The package's exception classes."""


class JvoError(Exception):
    """Base class of every error jvo raises on purpose."""


class ParamsError(JvoError, ValueError):
    """Invalid planner parameters (see `jvo.Params`)."""


class ScenarioError(JvoError, ValueError):
    """An invalid scenario: shapes, overlapping starts, goals inside obstacles, bad files."""


class StateError(JvoError, ValueError):
    """Team states that cannot be planned for (wrong shape, NaN or inf)."""


class StudyError(JvoError, RuntimeError):
    """A study directory that cannot be used as asked: another specification, another writer."""


class StudyWarning(UserWarning):
    """A study directory's problem that a study works around (an unreadable part, quarantined)."""
