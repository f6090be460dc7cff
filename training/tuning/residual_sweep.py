"""Choose the contact-consistency correction's parameters from contacts alone.

``python -m celldepth.training.tuning.residual_sweep MODEL.onnx --data DIR [DIR…] [--val-names-from
RUN/config.json | dataset] [--counts 50 150 205]`` runs an exported model (the engine's
pipeline, celldepth.runtime.predictor) on validation scenes with the held-out-contact protocol
of celldepth.training.data.split.heldout_scenes (per scene 30 % of the contacts held out, the model
given ``--counts`` of the rest, validated as the engine validates them) and prints, for no
correction and for each parameter set of a small grid (ring radii, Gaussian sigma, residual
clip), the mean held-out-contact MAE per count and over all counts. Dense depth is never
read and frozen test sets are refused (celldepth.training.tuning.scenes), so this is safe on real
rig
data and never touches a test set. The chosen set is
written into the model at export (``celldepth-train export … --residual-correction JSON``).
``--tta MODE`` scores with a test-time symmetry ensemble; ``--shipped-only`` scores just none
and the model's own setting.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from celldepth.core import contacts, symmetry
from celldepth.core.metrics import heldout_metrics
from celldepth.core.residual import ResidualCorrection
from celldepth.runtime.predictor import Predictor
from celldepth.training.tuning.nspn_sweep import names_from
from celldepth.training.tuning.scenes import add_dev_arguments, dev_scenes, open_dev

RINGS = ((2.0, 4.0), (3.0, 5.0), (4.0, 7.0), (5.0, 9.0))
SIGMAS = (0.0, 8.0, 16.0, 32.0)
CLIPS = (0.3, 1.0)


def grid() -> list[ResidualCorrection | None]:
    """None (no correction) then every (ring, sigma, clip) of the grid."""
    out: list[ResidualCorrection | None] = [None]
    for (r0, r1), sigma, clip in itertools.product(RINGS, SIGMAS, CLIPS):
        out.append(ResidualCorrection(r0, r1, sigma, clip))
    return out


def sweep(
    model: Predictor,
    data: list[Path],
    names: list[str] | None,
    counts: list[int],
    scenes: int,
    variants: list[ResidualCorrection | None],
    quiet: bool = False,
) -> dict[tuple[int, int], float]:
    """{(variant index, count): mean held-out-contact MAE (µm)} over the scenes."""
    ds = open_dev(data, "residual_sweep")
    px = float(ds.meta.pixel_size_um)
    scores: dict[tuple[int, int], list[float]] = {}
    for image, held, rest in dev_scenes(ds, names, scenes, "residual sweep", quiet):
        for n in counts:
            given = contacts.validate(rest[:n], image.shape[:2])
            raw = model.predict_raw(image, given, px)
            for k, post in enumerate(variants):
                depth = model.finish(raw, post)
                scores.setdefault((k, n), []).append(heldout_metrics(depth, held)["mae"])
    return {key: float(np.mean(v)) for key, v in scores.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model", type=Path, help="exported .onnx model")
    p.add_argument("--data", type=Path, nargs="+", required=True, help="dataset folder(s)")
    add_dev_arguments(p, [50, 150, 205])
    p.add_argument(
        "--tta",
        choices=list(symmetry.MODES),
        help="test-time symmetry ensemble to score with (default: the model's own)",
    )
    p.add_argument(
        "--shipped-only",
        action="store_true",
        help="score only no correction and the model's own (e.g. to compare --tta modes)",
    )
    args = p.parse_args(argv)
    names = names_from(args.val_names_from, args.data)
    model = Predictor.open(args.model)
    if args.tta is not None:
        model.tta = args.tta
    variants = [None, model.residual] if args.shipped_only else grid()
    results = sweep(model, args.data, names, args.counts, args.scenes, variants, args.quiet)
    head = " ".join(f"{n:>7d}" for n in args.counts)
    print(f"{'correction':58s} {head}    mean")
    for k, post in enumerate(variants):
        row = [results[(k, n)] for n in args.counts]
        label = "none" if post is None else json.dumps(post.to_json())
        cells = " ".join(f"{v:7.4f}" for v in row)
        print(f"{label:58s} {cells} {np.mean(row):7.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
