"""benchmarks/adapt_loop.py at ``--scale smoke``, end to end: simulated rig, a real server with
capture, `celldepth-train adapt` and the swap under load; the results say what happened and
the evaluation scenes never reach adapt's data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import adapt_loop
from celldepth.core.dataset import Dataset
from celldepth.training import cli

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The weights-only file of the recipe's smoke model (its .onnx beside it)."""
    run = tmp_path_factory.mktemp("recipe")
    assert cli.main(["recipe", "--scale", "smoke", "--out", str(run), "--seed", "0"]) == 0
    return run / "model" / "celldepth-recipe.pt"


def test_smoke_loop_adapts_swaps_and_reports(
    base: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bf = tmp_path / "bf"
    argv = ["simulate", "--out", str(bf), "--count", "2", "--seed", "3", "--width", "160"]
    assert cli.main([*argv, "--height", "128", "--contacts", "80", "--workers", "1"]) == 0
    work, out = tmp_path / "work", tmp_path / "results" / "adapt_loop"
    flags = ["--scale", "smoke", "--base", str(base), "--bf-data", str(bf)]
    assert adapt_loop.main([*flags, "--work", str(work), "--out", str(out)]) == 0

    res = json.loads(out.with_suffix(".json").read_text())
    assert res["command"].startswith("python benchmarks/adapt_loop.py --scale smoke")
    assert (
        res["rig"]["pixel_size_um"] == 0.4 and res["rig"]["capture_seed"] != res["rig"]["eval_seed"]
    )
    assert res["captures"]["posted"] == res["captures"]["written"] == 6
    assert res["captures"]["pixel_size_um"] == 0.4
    assert res["base"]["sha256"] == res["base"]["served_sha256"]
    assert res["adapt"]["decision"] == "accepted" and res["adapt"]["exit_code"] == 0
    swap = res["swap"]
    assert swap["served_is_adapted"] and swap["new"]["version"] != swap["old"]["version"]
    assert swap["answered_old"] > 0 and swap["answered_new"] > 0
    assert swap["failed"] == swap["unknown_version"] == swap["old_after_new"] == 0
    for part in (res["new_rig"], res["bf_dev"]):
        assert part["before"]["versions"] == [swap["old"]["version"]]
        assert part["after"]["versions"] == [swap["new"]["version"]]
        assert set(part["change"]) == {"60", "20"}
        assert all(v["delaunay_same"] for v in part["change"].values())
    assert {t["met"] for t in res["targets"]} <= {True, False}
    assert set(res["wall_s"]) >= {"simulate", "capture_post", "adapt", "swap_under_load"}

    printed = capsys.readouterr().out
    assert "| contacts | method | MAE µm before" in printed and "## Swap under load" in printed
    assert out.with_suffix(".md").read_text() in printed

    # adapt trained on the capture scenes only: none of the evaluation frames is in its data
    data, rig = Dataset(work / "adapt-data"), Dataset(work / "rig" / "eval")
    frames = [data.image(n) for n in data.names]
    assert len(frames) == 6
    for name in rig.names:
        assert not any(np.array_equal(rig.image(name), f) for f in frames)
