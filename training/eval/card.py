"""Model card (NAME.json + NAME.md beside NAME.onnx) from an evaluation report.

The JSON is read by service/runtime/card.py as a sidecar: it adds what the ONNX metadata lacks
(data, evaluation, commands). The ONNX ``metrics`` metadata holds the *validation* record of
the checkpoint; the card's ``test_metrics`` hold the evaluation on the test scenes.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from celldepth.core import symmetry

INPUTS = {
    "image": "normalized grey image, float32 (1, 1, H, W) (preprocess.normalize_image)",
    "sparse": "local-spread contact heights, float32 (1, 1, H, W) µm",
    "weight": "local-spread weight, float32 (1, 1, H, W) in [0, 1]",
    "fill": "global (Delaunay) fill, float32 (1, 1, H, W) µm",
}


def _dataset_info(path: str) -> dict[str, Any]:
    meta_path = Path(path) / "dataset.json"
    if not meta_path.exists():
        return {"path": path}
    meta = json.loads(meta_path.read_text())
    keep = ("pixel_size_um", "tip_diameter_um", "modality", "source", "generator", "command")
    return {"path": path, **{k: meta[k] for k in keep if k in meta}}


def _training_data(value: str | Sequence[str] | None) -> list[dict[str, Any]]:
    """One info dict per training folder (``--train-data`` may name several)."""
    paths = [value] if isinstance(value, str) else list(value or [])
    return [_dataset_info(str(p)) for p in paths if str(p)]


def headline(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """{count: {method: {mae, rmse, imae, irmse, mae_vs_delaunay, heldout_mae,
    heldout_vs_delaunay, mae_vs_edge_aware, heldout_vs_edge_aware, ci}}} (ci: the 95 %
    bootstrap intervals, celldepth.training.eval.report)."""
    out: dict[str, Any] = {}
    keys = ("mae", "rmse", "imae", "irmse", "mae_vs_delaunay", "heldout_mae")
    later = ("heldout_vs_delaunay", "mae_vs_edge_aware", "heldout_vs_edge_aware", "ci")
    for r in rows:
        entry = {k: r.get(k) for k in keys}
        entry.update({k: r[k] for k in later if k in r})
        out.setdefault(str(r["count"]), {})[r["method"]] = entry
    return out


def build_card(
    report: dict[str, Any], meta: dict[str, Any], commands: dict[str, str]
) -> dict[str, Any]:
    """The card dict: identity, interface, training, data and test metrics."""
    train_cfg = meta.get("training_config", {}) or {}
    return {
        "name": meta.get("name", "celldepth-default"),
        "version": meta.get("version", "0"),
        "sha256": report["model"]["sha256"],
        "file": Path(report["model"]["path"]).name,
        "pixel_size_um": meta.get("pixel_size_um"),
        "tip_diameter_um": meta.get("tip_diameter_um"),
        "pad_multiple": meta.get("pad_multiple", 32),
        "inputs": INPUTS,
        "output": "depth: float32 (1, 1, H, W) µm ≥ 0; H, W multiples of 32 (engine pads/crops)",
        "opset": meta.get("opset"),
        "model_config": meta.get("model_config"),
        "training_config": train_cfg,
        "validation_metrics": meta.get("metrics"),
        "training_data": _training_data(report.get("train_data")),
        # what the network trained on, from the export: content + split sha256 per folder
        "training_data_hashes": meta.get("training_data"),
        "weights_sha256": meta.get("weights_sha256"),  # of NAME.pt beside NAME.onnx
        "postprocess": meta.get("postprocess"),
        "tta": meta.get("tta", "none"),
        "retagged_from": meta.get("retagged_from"),
        "supervision": "weak: contacts only (70/30 input/held-out split per iteration); "
        "dense depth never read in training",
        "test_data": {
            n: _dataset_info(d["path"]) | {"n_scenes": d["n_scenes"], "testset": d.get("testset")}
            for n, d in report["datasets"].items()
        },
        "test_metrics": {n: headline(d["rows"]) for n, d in report["datasets"].items()},
        "evaluation_seed": report["seed"],
        "commands": commands,
    }


def card_md(card: dict[str, Any], evaluation_md: str, notes: str = "") -> str:
    """Markdown model card: summary, interface, training, commands, then the full tables."""
    cfg = card["training_config"]
    lines = [
        f"# {card['name']} {card['version']}",
        "",
        f"- file `{card['file']}`, sha256 `{card['sha256']}`",
        f"- pixel size {card['pixel_size_um']} µm/px (other sizes are resampled by "
        f"celldepth.core.rescale), tip {card['tip_diameter_um']} µm, pad multiple "
        f"{card['pad_multiple']}",
        f"- architecture {cfg.get('arch')} width {cfg.get('model_width')}, NSPN iterations "
        f"{cfg.get('nspn_iterations')} (refine {cfg.get('refine')})",
        f"- {card['supervision']}",
        *(
            f"- training data: `{d.get('path')}` ({d.get('command', '')})"
            for d in card["training_data"]
        ),
        f"- post-processing: {_post_md(card.get('postprocess'))}",
        f"- test-time ensemble: {_tta_md(card.get('tta'))}",
        *(
            [
                f"- retagged from sha256 `{r.get('sha256')}` (version {r.get('version')}; "
                f"changed {', '.join(r.get('changed', []))}; same graph and weights)"
            ]
            if isinstance((r := card.get("retagged_from")), dict)
            else []
        ),
        "",
        *(["## Notes and limitations", "", notes.strip(), ""] if notes.strip() else []),
        "## Inputs and output",
        "",
        *(f"- `{k}`: {v}" for k, v in card["inputs"].items()),
        f"- `depth` (output): {card['output']}",
        "",
        "## Reproduce",
        "",
        *(f"- {k}: `{v}`" for k, v in card["commands"].items()),
        "",
        "## Training config",
        "",
        "```json",
        json.dumps(cfg, indent=1),
        "```",
        "",
        evaluation_md.replace("# Evaluation of", "## Evaluation of"),
    ]
    return "\n".join(lines) + "\n"


def _tta_md(tta: object) -> str:
    passes = len(symmetry.MODES.get(str(tta or "none"), ()))
    if passes == 1:
        return "none (one pass)"
    return f"{tta} ({passes or '?'} mirrored/transposed passes averaged; celldepth.core.symmetry)"


def _post_md(post: object) -> str:
    if not isinstance(post, dict) or not post.get("residual_correction"):
        return "none (the network's map is served as is)"
    params = ", ".join(f"{k} {v}" for k, v in post["residual_correction"].items())
    return f"contact-consistency correction (celldepth.core.residual): {params}"


def write_card(
    model_path: str | Path,
    report: dict[str, Any],
    meta: dict[str, Any],
    commands: dict[str, str],
    evaluation_md: str,
    notes: str = "",
) -> tuple[Path, Path]:
    """Write NAME.json and NAME.md beside ``model_path``; returns both paths."""
    model_path = Path(model_path)
    card = build_card(report, meta, commands)
    if notes.strip():
        card["notes"] = notes.strip()
    js, md = model_path.with_suffix(".json"), model_path.with_suffix(".md")
    js.write_text(json.dumps(card, indent=1, default=str) + "\n")
    md.write_text(card_md(card, evaluation_md, notes))
    return js, md


def write_from_report(
    model_path: str | Path,
    report_dir: str | Path,
    report: dict[str, Any],
    meta: dict[str, Any],
    train_data: list[Any],
    commands: dict[str, str],
    notes_path: str | Path | None,
) -> tuple[Path, Path]:
    """The card of an evaluation report in ``report_dir`` (its evaluation.md is embedded);
    ``commands`` gain the report's own evaluate command."""
    report = {**report, "train_data": [str(p) for p in train_data]}
    commands = {**commands, "evaluate": report["command"]}
    notes = Path(notes_path).read_text() if notes_path else ""
    md_text = (Path(report_dir) / "evaluation.md").read_text()
    return write_card(model_path, report, meta, commands, md_text, notes)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", type=Path, help="the evaluated .onnx model")
    p.add_argument("--report", type=Path, required=True, help="evaluate's --out folder")
    p.add_argument("--train-data", nargs="*", default=[], help="training dataset folder(s)")
    p.add_argument("--card-notes", type=Path, help="markdown notes/limitations file")
    p.add_argument("--card-command", nargs="*", default=[], metavar="STEP=COMMAND")


def run(args: argparse.Namespace) -> int:
    """Rewrite MODEL.json/.md from an existing report (no re-evaluation); the report must be of
    this very file (same sha256)."""
    import sys

    from celldepth.runtime.predictor import Predictor
    from celldepth.training.config import name_value_pairs

    report = json.loads((args.report / "evaluation.json").read_text())
    model = Predictor.open(args.model)
    if report["model"]["sha256"] != model.card.sha256:
        print(
            f"card: {args.report}/evaluation.json is of sha256 {report['model']['sha256'][:12]}, "
            f"not of {args.model} ({model.card.sha256[:12]}); re-run evaluate",
            file=sys.stderr,
        )
        return 1
    commands = dict(name_value_pairs(args.card_command, "--card-command"))
    meta = model.metadata()
    paths = write_from_report(
        args.model, args.report, report, meta, args.train_data, commands, args.card_notes
    )
    for path in paths:
        print(f"wrote {path}")
    return 0
