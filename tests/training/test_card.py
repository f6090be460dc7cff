"""Model card: training folders, post-processing and the evaluation headline."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from celldepth.training.eval.card import build_card, card_md
from tests.training.tiny_scenes import write_dataset


def test_card_lists_every_training_folder_and_the_post_processing(tmp_path: Path) -> None:
    a, b = write_dataset(tmp_path / "a", 1, 1), write_dataset(tmp_path / "b", 1, 2)
    ci = {"mae": [0.25, 0.35], "mae_vs_delaunay": [0.35, 0.45]}
    rows = [
        {"count": 50, "method": "network", "mae": 0.3, "mae_vs_delaunay": 0.4, "ci": ci},
        {"count": 50, "method": "delaunay", "mae": 0.75, "mae_vs_delaunay": 1.0},
    ]
    ts = {"name": "bf-main-sim2", "sha256": "cd" * 32, "frozen": True, "generator": "sim 2"}
    report = {
        "model": {"sha256": "ab" * 32, "path": str(tmp_path / "m.onnx")},
        "datasets": {"main": {"path": str(a), "n_scenes": 1, "rows": rows, "testset": ts}},
        "seed": 0,
        "train_data": [str(a), str(b)],
    }
    post = {"residual_correction": {"ring_inner_px": 4.0, "sigma_px": 16.0}}
    meta = {"name": "m", "version": "2.0.0", "training_config": {"arch": "celldepth"}}
    card = build_card(report, {**meta, "postprocess": post}, {"train": "celldepth-train train"})
    assert [d["path"] for d in card["training_data"]] == [str(a), str(b)]
    assert card["test_metrics"]["main"]["50"]["network"]["mae"] == 0.3
    assert card["test_metrics"]["main"]["50"]["network"]["ci"] == ci  # intervals kept
    assert card["test_data"]["main"]["testset"] == ts  # the set's name and content hash
    text = card_md(card, "# Evaluation of m\n")
    assert f"training data: `{a}`" in text and f"training data: `{b}`" in text
    assert "contact-consistency correction" in text and "sigma_px 16.0" in text
    plain = card_md(build_card(report | {"train_data": str(a)}, meta, {}), "")
    assert "post-processing: none" in plain and f"training data: `{a}`" in plain


def test_card_command_rebuilds_from_a_report_of_the_same_file_only(tmp_path: Path) -> None:
    import argparse
    import hashlib
    import json

    from celldepth.training.eval import card
    from tests.service.conftest import write_tiny_model

    model = write_tiny_model(tmp_path / "m.onnx", extra_meta={"tta": "flip4"})
    sha = hashlib.sha256(model.read_bytes()).hexdigest()
    a = write_dataset(tmp_path / "a", 1, 1)
    rows = [{"count": 50, "method": "network", "mae": 0.3, "mae_vs_delaunay": 0.4}]
    report: dict[str, Any] = {
        "model": {"sha256": sha, "path": str(model)},
        "datasets": {"main": {"path": str(a), "n_scenes": 1, "rows": rows}},
        "seed": 0,
        "command": "celldepth-train evaluate --model m.onnx",
    }
    out = tmp_path / "report"
    out.mkdir()
    (out / "evaluation.json").write_text(json.dumps(report))
    (out / "evaluation.md").write_text("# Evaluation of m\n\n| table |\n")
    (tmp_path / "notes.md").write_text("Known weaknesses: tiny.")
    parser = argparse.ArgumentParser()
    card.add_arguments(parser)
    argv = [str(model), "--report", str(out), "--train-data", str(a)]
    argv += ["--card-notes", str(tmp_path / "notes.md"), "--card-command", "train=make it"]
    assert card.run(parser.parse_args(argv)) == 0
    text = model.with_suffix(".md").read_text()
    assert "Known weaknesses: tiny." in text and "| table |" in text
    assert "train: `make it`" in text and "evaluate: `celldepth-train evaluate" in text
    assert "test-time ensemble: flip4 (4 mirrored/transposed passes" in text
    report["model"]["sha256"] = "00" * 32
    (out / "evaluation.json").write_text(json.dumps(report))
    assert card.run(parser.parse_args(argv)) == 1
