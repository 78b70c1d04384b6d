"""The result store of a study directory: atomic Parquet parts, one per finished task.

Layout of ``DIR``::

    study.json                 the study's configurations (`jvo.study.ResolvedSpec` records)
    .lock                      the writer's advisory lock (holds its pid)
    parts/<task>.parquet       one part per finished batch (rows of its runs), written atomically
    quarantine/<task>.parquet  parts that could not be read (their runs are redone)
    trajectories/<run>.npz     optional `jvo.Run` records (compressed), written before their part
    runs.parquet               the merged table (rewritten when a study command finishes)

A part is written to a temporary name (``.<name>.<pid>-<uuid>.tmp``), flushed to disk, renamed
(atomic on POSIX) and the directory is fsynced: a study killed at any instant leaves whole parts
only, so a rerun skips exactly the finished runs. One writer at a time: a study holds
``DIR/.lock`` (`fcntl.flock`) while it runs, and a second one is refused. Only the client
process writes; workers return rows. Reading (`table`, the summary) takes no lock.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import uuid
import warnings
from pathlib import Path

from .._errors import StudyError, StudyWarning

__all__ = ["ResultStore"]

STALE_TMP_S = 3600.0
"""Age [s] after which a temporary file is taken for the remains of a killed writer."""


def _fsync_dir(path: Path) -> None:
    """Make a rename in directory ``path`` durable (where the platform can open directories)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


class ResultStore:
    """Read and write a study directory (see the module docstring)."""

    def __init__(self, root):
        self.root = Path(root)
        self.parts = self.root / "parts"
        self.trajectories = self.root / "trajectories"
        self.quarantined = self.root / "quarantine"

    @contextlib.contextmanager
    def lock(self):
        """Hold the directory's writer lock for the block (created if missing).

        Raises:
            StudyError: another process holds it (the message gives its pid), or ``root`` is
                not a directory.
        """
        if self.root.exists() and not self.root.is_dir():
            raise StudyError(f"{self.root} is not a directory: give a new or a study directory.")
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no advisory locks
            yield
            return
        self.root.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.root / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                raise StudyError(
                    f"{self.root} is in use by another study (pid {pid}): wait for it to finish, "
                    "or give another directory."
                ) from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            yield
        finally:
            os.close(fd)  # releases the lock

    def configurations(self) -> list[dict]:
        """The study configurations recorded in ``study.json``, oldest first ([] if none)."""
        path = self.root / "study.json"
        if not path.exists():
            return []
        try:
            data = json.loads(path.read_text())
            return list(data["configurations"]) if "configurations" in data else [dict(data)]
        except (ValueError, TypeError, KeyError) as exc:
            raise StudyError(
                f"{path} is unreadable ({exc}): move it away to use {self.root} for a new study."
            ) from exc

    def spec_dict(self) -> dict | None:
        """The `jvo.study.StudySpec` record of the latest configuration (None if none)."""
        configs = self.configurations()
        return configs[-1]["spec"] if configs else None

    def create(self, record: dict, force: bool = False) -> None:
        """Record the study configuration ``record`` (`jvo.study.ResolvedSpec.record`); a writer
        calls it under `lock`. Removes temporary files older than `STALE_TMP_S` (the remains of
        killed writers); another writer's recent ones stay.

        A configuration already recorded is resumed. Another one is refused unless ``force``:
        then it is added beside the old ones (their rows stay, under their own ids). The refusal
        lists what differs from the closest recorded configuration.

        Raises:
            StudyError: the directory holds another configuration and ``force`` is False; the
                message lists what differs.
        """
        from ._spec import differences

        self.parts.mkdir(parents=True, exist_ok=True)
        now = time.time()
        for tmp in self.root.rglob(".*.tmp"):
            with contextlib.suppress(FileNotFoundError):
                if now - tmp.stat().st_mtime > STALE_TMP_S:
                    tmp.unlink()
        configs = self.configurations()
        same = [c for c in configs if c.get("id") == record["id"]]
        if same:
            same[0]["spec"] = record["spec"]  # runs and batch_size of the latest command
        elif configs and not force:
            where = f"{self.root / 'study.json'}"
            # the recorded configuration closest to the requested one (the latest on ties)
            closest = min((differences(c, record, where) for c in reversed(configs)), key=len)
            shown = closest[:6] + ([f"and {len(closest) - 6} more"] if len(closest) > 6 else [])
            what = "; ".join(shown)
            raise StudyError(
                f"{self.root} holds a study of another specification ({what}). Resume it with its "
                "own arguments, give another directory, or pass --force (force=True) to add this "
                "specification as a new configuration beside the old one (rows are never pooled)."
            )
        else:
            configs.append(record)
        text = json.dumps({"configurations": configs}, indent=2).encode()
        _atomic_write(self.root / "study.json", lambda f: f.write(text))

    def _schema(self):
        import pyarrow as pa

        from ._worker import COLUMNS

        types = {
            "run_id": pa.string(),
            "config_id": pa.string(),
            "study_config_id": pa.string(),
            "scenario": pa.string(),
            "planner": pa.string(),
            "params": pa.string(),
            "code_version": pa.string(),
            "success": pa.bool_(),
            "safe": pa.bool_(),
            "reached": pa.bool_(),
        }
        ints = {
            "steps",
            "run_index",
            "seed",
            "study_seed",
            "n_agents",
            "collisions",
            "soft_steps",
            "nodes_max",
            "time_limited_steps",
            "n_deadlocked",
        }
        return pa.schema([(c, types.get(c, pa.int64() if c in ints else pa.float64())) for c in COLUMNS])

    def write_part(self, name: str, rows: list[dict], runs=None) -> Path:
        """Write one finished task: its trajectories (if any), then its rows (atomically).

        Args:
            name: the part's name (`Task.name`).
            rows: the task's result rows (`run_row`), one per run.
            runs: the task's `jvo.Run` records, kept under ``trajectories/``; or None.

        Returns:
            The part's Parquet file.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        if runs is not None:
            self.trajectories.mkdir(parents=True, exist_ok=True)
            for row, run in zip(rows, runs, strict=True):
                run.save(self.trajectories / f"{row['run_id']}.npz")
            _fsync_dir(self.trajectories)
        table = pa.Table.from_pylist(rows, schema=self._schema())
        path = self.parts / f"{name}.parquet"
        _atomic_write(path, lambda f: pq.write_table(table, f))
        return path

    def _part_files(self) -> list[Path]:
        return sorted(self.parts.glob("*.parquet")) if self.parts.exists() else []

    def _try_read(self, path: Path, columns=None):
        """(table, None) of a part, or (None, reason) when it cannot be read."""
        import pyarrow as pa

        try:
            return self._read(path, columns), None
        except (pa.ArrowException, OSError, ValueError, KeyError) as exc:
            return None, f"{type(exc).__name__}: {exc}"

    def _skip(self, path: Path, reason: str) -> None:
        then = (
            "resuming the study rewrites it"
            if path.parent == self.root
            else f"resuming the study moves it to {self.quarantined}/ and redoes its runs"
        )
        warnings.warn(f"{path}: unreadable, skipped ({reason}); {then}.", StudyWarning, stacklevel=3)

    def table(self):
        """Every finished run as one pyarrow Table, sorted by run id (empty table if none).

        Unreadable parts are skipped with a `jvo.study.StudyWarning` (see `quarantine`).
        """
        import pyarrow as pa

        files = self._part_files()
        if not files:
            merged = self.root / "runs.parquet"
            if not merged.exists():
                return self._schema().empty_table()
            table, reason = self._try_read(merged)
            if table is None:
                self._skip(merged, reason)
                return self._schema().empty_table()
            return table
        tables = []
        for f in files:
            part, reason = self._try_read(f)
            if part is None:
                self._skip(f, reason)
            else:
                tables.append(part)
        table = pa.concat_tables(tables) if tables else self._schema().empty_table()
        return table.sort_by("run_id")

    def _read(self, path, columns=None):
        """One part in the current schema; columns added since it was written read as nulls."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        schema = self._schema()
        fields = [f for f in schema if columns is None or f.name in columns]
        part = pq.read_table(path, columns=columns)
        if "run_id" not in part.column_names or part.column("run_id").null_count:
            raise KeyError("no run ids")
        arrays = [
            part.column(f.name).cast(f.type)
            if f.name in part.column_names
            else pa.nulls(part.num_rows, f.type)
            for f in fields
        ]
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields))

    def quarantine(self) -> list[Path]:
        """Move every part that cannot be read to ``quarantine/``, with a `jvo.study.StudyWarning`
        each: their runs then count as not finished, and a resumed study redoes them. A writer
        calls it under `lock`.

        Returns:
            The new paths of the moved parts.
        """
        moved = []
        for path in self._part_files():
            _, reason = self._try_read(path)
            if reason is None:
                continue
            self.quarantined.mkdir(exist_ok=True)
            dest = self.quarantined / path.name
            n = 1
            while dest.exists():
                dest = self.quarantined / f"{path.stem}.{n}{path.suffix}"
                n += 1
            os.replace(path, dest)
            _fsync_dir(self.quarantined)
            _fsync_dir(self.parts)
            warnings.warn(
                f"{path}: unreadable part ({reason}); moved to {dest}, its runs will be redone.",
                StudyWarning,
                stacklevel=2,
            )
            moved.append(dest)
        return moved

    def done(self) -> set[str]:
        """Run ids of every finished run (unreadable parts skipped with a warning)."""
        out = set()
        for f in self._part_files():
            part, reason = self._try_read(f, columns=["run_id"])
            if part is None:
                self._skip(f, reason)
            else:
                out.update(part.column("run_id").to_pylist())
        return out

    def write_merged(self) -> Path:
        """Rewrite ``runs.parquet``: every finished run (`table`)."""
        import pyarrow.parquet as pq

        table = self.table()
        path = self.root / "runs.parquet"
        _atomic_write(path, lambda f: pq.write_table(table, f))
        return path
