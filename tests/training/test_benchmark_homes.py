"""The benchmark helpers have one home (docs/performance.md, "Where a benchmark lives"): the
scripts in benchmarks/ reuse service/bench's timing, statistics, frame and server helpers
instead of defining their own under the same name."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HOMES = [ROOT / "service" / "bench" / name for name in ("common.py", "server.py")]


def _functions(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.name.lstrip("_") for n in tree.body if isinstance(n, ast.FunctionDef)}


def test_benchmark_scripts_define_none_of_the_suites_helpers() -> None:
    shared = set().union(*map(_functions, HOMES)) - {"main"}
    assert {"time_ms", "stats", "loadavg", "synthetic_frame", "take_turns"} <= shared
    again = {
        str(path.relative_to(ROOT)): sorted(_functions(path) & shared)
        for path in sorted((ROOT / "benchmarks").glob("*.py"))
        if _functions(path) & shared
    }
    assert not again, f"defined again instead of imported from service/bench: {again}"
