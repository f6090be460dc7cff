"""DIAGNOSTIC ONLY: dense-truth MAE of an exported model on a development set, with and
without corrections.

Not a choice path: nothing in the training recipe or the tuning sweeps calls it, and no
model, correction or ensemble is chosen from its numbers (choices use held-out contacts only:
celldepth.training.tuning.*; tests/training/test_tuning.py checks that nothing under training/ or
service/ code names this script). It shows how far the held-out-contact choice is from what dense
truth would have picked. Frozen test sets are refused. Per scene a seeded
random ``count`` of its contacts is the input (celldepth.training.data.split.choose_inputs, rng 0,
one
permutation per scene, in order), validated as the engine validates it; the model runs through
the engine's pipeline (celldepth.runtime.predictor).

    python benchmarks/dense_dev_check.py DEV_DIR MODEL.onnx 50,150,300 [tta=MODE] [r0,r1,s,clip ...]

``tta=MODE`` scores with that test-time symmetry ensemble (celldepth.core.symmetry) instead of
the model's own.

Prints, per count, the mean MAE (µm) vs depth/ for no correction and for each setting given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from celldepth.core import contacts, symmetry
from celldepth.core.dataset import Dataset
from celldepth.core.residual import ResidualCorrection
from celldepth.runtime.predictor import Predictor
from celldepth.training.data.split import choose_inputs
from celldepth.training.eval.guard import refuse_test_scenes
from celldepth.training.eval.manifest import TestSetError


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data", help="development dataset folder (with depth/)")
    p.add_argument("model", help="exported .onnx model")
    p.add_argument("counts", help="given contacts, comma-separated: 50,150,300")
    p.add_argument("settings", nargs="*", help="tta=MODE and r0,r1,s,clip corrections")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    data, model_path = args.data, args.model
    counts = [int(c) for c in args.counts.split(",")]
    try:
        refuse_test_scenes(data, "dense_dev_check")
    except TestSetError as exc:
        raise SystemExit(str(exc)) from None
    ds, model = Dataset(data), Predictor.open(model_path)
    variants: dict[str, ResidualCorrection | None] = {"none": None}
    for arg in args.settings:
        if arg.startswith("tta="):
            model.tta = symmetry.check_mode(arg.removeprefix("tta="), "tta")
        else:
            variants[arg] = ResidualCorrection(*map(float, arg.split(",")))
    for count in counts:
        rng = np.random.default_rng(0)
        acc: dict[str, list[float]] = {k: [] for k in variants}
        for name in ds.names:
            gt = ds.depth(name)
            if gt is None:
                raise SystemExit(f"{data}: scene {name} has no depth/ (a dev set needs it)")
            image = ds.image(name)
            given, _ = choose_inputs(ds.contacts(name).points, count, rng)
            cset = contacts.validate(given, image.shape[:2])
            raw = model.predict_raw(image, cset, ds.meta.pixel_size_um)
            for key, post in variants.items():
                acc[key].append(float(np.abs(model.finish(raw, post) - gt).mean()))
        print(count, {k: round(float(np.mean(v)), 4) for k, v in acc.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
