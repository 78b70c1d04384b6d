"""Smoke run of `bench/nodes.py --small` (the time-per-node benchmark) on the stored dense problems."""

import importlib.util
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]


def test_nodes_bench_small_runs(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("bench_nodes", _ROOT / "bench" / "nodes.py")
    nodes = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(nodes)
    out = tmp_path / "nodes.md"
    dumps = _ROOT / "tests" / "bnb" / "data" / "dense"
    assert nodes.main(["--small", "--dumps", str(dumps), "--out", str(out)]) == 0
    text = out.read_text()
    assert "| new | 5 |" in text and "ms / node" in text
    assert text in capsys.readouterr().out
