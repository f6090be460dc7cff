"""celldepth.training.eval.seeds: the seed table from evaluate reports, and its refusal of reports
scored on different test-set content."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from celldepth.training.eval import seeds


def _report(folder: Path, mae: float, sha: str = "abc") -> Path:
    rows = [
        {"count": 300, "method": "network", "mae": mae},
        {"count": 300, "method": "delaunay", "mae": 0.4},
    ]
    body = {"counts": [300], "datasets": {"main": {"testset": {"sha256": sha}, "rows": rows}}}
    folder.mkdir(parents=True)
    (folder / "evaluation.json").write_text(json.dumps(body))
    return folder


def test_mean_sd_and_ratios(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = _report(tmp_path / "a", 0.2), _report(tmp_path / "b", 0.3)
    seeds.main([f"s1={a}", f"s2={b}", "--out", str(tmp_path / "t.md")])
    line = next(row for row in capsys.readouterr().out.splitlines() if row.startswith("| main"))
    assert "0.200 (0.50)" in line and "0.300 (0.75)" in line
    assert "0.250 ± 0.071" in line and line.endswith("0.400 |")
    assert (tmp_path / "t.md").read_text().count("| main") == 1


def test_reports_on_other_content_are_refused(tmp_path: Path) -> None:
    a, b = _report(tmp_path / "a", 0.2), _report(tmp_path / "b", 0.3, sha="other")
    with pytest.raises(SystemExit, match="other content"):
        seeds.main([f"s1={a}", f"s2={b}"])
