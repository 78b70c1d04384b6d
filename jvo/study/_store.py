"""The result store of a study directory: atomic Parquet parts, one per finished task.

Layout of ``DIR``::

    study.json                 the spec and code version of the last command
    parts/<task>.parquet       one part per finished batch (rows of its runs), written atomically
    trajectories/<run>.npz     optional `jvo.Run` records (compressed), written before their part
    runs.parquet               the merged table (rewritten when a study command finishes)

A part is written to a temporary name, flushed to disk and renamed (atomic on POSIX): a study
killed at any instant leaves whole parts only, so a rerun skips exactly the finished runs.
Only the client process writes; workers return rows.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["ResultStore"]


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class ResultStore:
    """Read and write a study directory (see the module docstring)."""

    def __init__(self, root):
        self.root = Path(root)
        self.parts = self.root / "parts"
        self.trajectories = self.root / "trajectories"

    def create(self, spec_dict: dict, code_version: str) -> None:
        self.parts.mkdir(parents=True, exist_ok=True)
        for stale in self.root.rglob(".*.tmp"):  # torn writes of a killed command
            stale.unlink(missing_ok=True)
        text = json.dumps({"spec": spec_dict, "code_version": code_version}, indent=2).encode()
        _atomic_write(self.root / "study.json", lambda f: f.write(text))

    def spec_dict(self) -> dict | None:
        path = self.root / "study.json"
        return json.loads(path.read_text())["spec"] if path.exists() else None

    def _schema(self):
        import pyarrow as pa

        from ._worker import COLUMNS

        types = {
            "run_id": pa.string(), "config_id": pa.string(), "scenario": pa.string(),
            "planner": pa.string(), "params": pa.string(), "code_version": pa.string(),
            "success": pa.bool_(), "safe": pa.bool_(), "reached": pa.bool_(),
        }
        ints = {"steps", "run_index", "seed", "study_seed", "n_agents", "collisions", "soft_steps",
                "nodes_max", "time_limited_steps", "n_deadlocked"}
        return pa.schema([(c, types.get(c, pa.int64() if c in ints else pa.float64()))
                          for c in COLUMNS])

    def write_part(self, name: str, rows: list[dict], runs=None) -> Path:
        """Write one finished task: its trajectories (if any), then its rows (atomically)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if runs is not None:
            self.trajectories.mkdir(parents=True, exist_ok=True)
            for row, run in zip(rows, runs, strict=True):
                run.save(self.trajectories / f"{row['run_id']}.npz")
        table = pa.Table.from_pylist(rows, schema=self._schema())
        path = self.parts / f"{name}.parquet"
        _atomic_write(path, lambda f: pq.write_table(table, f))
        return path

    def table(self):
        """Every finished run as one pyarrow Table, sorted by run id (empty table if none)."""
        import pyarrow as pa

        files = sorted(self.parts.glob("*.parquet")) if self.parts.exists() else []
        if not files:
            merged = self.root / "runs.parquet"
            return self._read(merged) if merged.exists() else self._schema().empty_table()
        table = pa.concat_tables([self._read(f) for f in files])
        return table.sort_by("run_id")

    def _read(self, path):
        """One part in the current schema; columns added since it was written read as nulls."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        schema = self._schema()
        part = pq.read_table(path)
        columns = [part.column(f.name).cast(f.type) if f.name in part.column_names
                   else pa.nulls(part.num_rows, f.type) for f in schema]
        return pa.Table.from_arrays(columns, schema=schema)

    def done(self) -> set[str]:
        """Run ids of every finished run."""
        if not self.parts.exists():
            return set()
        import pyarrow.parquet as pq

        out = set()
        for f in self.parts.glob("*.parquet"):
            out.update(pq.read_table(f, columns=["run_id"]).column("run_id").to_pylist())
        return out

    def write_merged(self) -> Path:
        import pyarrow.parquet as pq

        table = self.table()
        path = self.root / "runs.parquet"
        _atomic_write(path, lambda f: pq.write_table(table, f))
        return path
