"""DIAGNOSTIC ONLY: dense-truth MAE per scene and per cell family of models on a development set.

Not a choice path (as benchmarks/dense_dev_check.py): it shows *where* models differ, scene by
scene, beside a Delaunay fill of the same contacts. Frozen test sets are refused. Per scene a
seeded random ``--count`` of its contacts is the input (celldepth.training.data.split.choose_inputs,
``rng(0)`` per scene), each model runs one pass (``tta=none``, no correction) through the
engine's pipeline (celldepth.runtime.predictor) at the scene's own pixel size.

    python benchmarks/dense_dev_by_family.py data/dev-mix A.onnx B.onnx [--count 300]

Prints one line per scene (contrast, bit depth, family, pixel size, each model's MAE µm, then
Delaunay's) and the means per family and over all scenes.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from celldepth.core import contacts
from celldepth.core.baselines import delaunay_fill
from celldepth.core.dataset import Dataset
from celldepth.runtime.predictor import Predictor
from celldepth.training.data.split import choose_inputs
from celldepth.training.eval.guard import refuse_test_scenes
from celldepth.training.eval.manifest import TestSetError


def scene_meta(data: Path) -> dict[str, dict[str, object]]:
    """scenes.jsonl of a simulated set, by scene name (empty for a set without it)."""
    path = data / "scenes.jsonl"
    if not path.is_file():
        return {}
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {str(r["name"]): r for r in rows if "name" in r}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path)
    p.add_argument("models", type=Path, nargs="+")
    p.add_argument("--count", type=int, default=300)
    args = p.parse_args(argv)
    try:
        refuse_test_scenes(str(args.data), "dense_dev_by_family")
    except TestSetError as exc:
        raise SystemExit(str(exc)) from None
    ds, meta = Dataset(str(args.data)), scene_meta(args.data)
    preds = [Predictor.open(str(m)) for m in args.models]
    for pred in preds:
        pred.tta = "none"
    groups: dict[str, list[list[float]]] = defaultdict(list)
    print("scene contrast bits family px_um " + " ".join(m.stem for m in args.models) + " delaunay")
    for name in ds.names:
        truth, image = ds.depth(name), ds.image(name)
        if truth is None:
            raise SystemExit(f"{args.data}: scene {name} has no depth/ (a dev set needs it)")
        m = meta.get(name, {})
        px = float(m.get("pixel_size_um", ds.meta.pixel_size_um))  # type: ignore[arg-type]
        given, _ = choose_inputs(ds.contacts(name).points, args.count, np.random.default_rng(0))
        cset = contacts.validate(given, image.shape[:2])
        row = [
            float(np.abs(pr.finish(pr.predict_raw(image, cset, px), None) - truth).mean())
            for pr in preds
        ]
        row.append(float(np.abs(delaunay_fill(given, image.shape[:2]) - truth).mean()))
        family = str(m.get("family", "?"))
        groups[family].append(row)
        groups["all"].append(row)
        cells = " ".join(f"{v:.3f}" for v in row)
        print(
            f"{name} {m.get('contrast', '?')} {m.get('bit_depth', '?')} {family} {px:.3f} {cells}"
        )
    print(
        "\nmean MAE µm per family (scenes): "
        + " | ".join(m.stem for m in args.models)
        + " | delaunay"
    )
    for family, rows in sorted(groups.items()):
        means = np.mean(np.asarray(rows), axis=0)
        print(f"{family} ({len(rows)}): " + " | ".join(f"{v:.3f}" for v in means))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
