"""Choose the test-time ensemble (and a model ensemble) from held-out contacts.

``python -m celldepth.training.tuning.tta_sweep M.onnx [M2.onnx …] --data DIR [DIR…] [--modes none
hflip flip4 d4] [--counts 50 150 300] [--scenes 12] [--val-names-from RUN/config.json |
dataset]`` runs each exported model through the engine's pipeline
(celldepth.runtime.predictor, with the model's own correction) once per symmetry mode
(celldepth.core.symmetry.MODES) on development scenes with the held-out-contact protocol
(celldepth.training.tuning.scenes: 30 % of each scene's contacts held out, the model given
``--counts`` of the rest) and prints the mean held-out-contact MAE (µm) per model, mode and
count. With two models or more it also scores their ensemble: the per-pixel mean of the
models' corrected maps, row ``ensemble``. Dense depth is never read and frozen test sets are
refused. The chosen mode is written into the model with ``celldepth-train retag … --tta MODE``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from celldepth.core import contacts, symmetry
from celldepth.core.metrics import heldout_metrics
from celldepth.runtime.predictor import Predictor
from celldepth.training.data.split import input_subset
from celldepth.training.tuning.nspn_sweep import names_from
from celldepth.training.tuning.scenes import add_dev_arguments, dev_scenes, open_dev

ENSEMBLE = "ensemble"


def sweep(
    models: dict[str, Predictor],
    data: Path | list[Path],
    names: list[str] | None,
    counts: list[int],
    scenes: int,
    modes: list[str],
    quiet: bool = False,
) -> dict[tuple[str, str, int], float]:
    """{(model label or ``ensemble``, mode, count): mean held-out-contact MAE (µm)}."""
    ds = open_dev(data, "tta_sweep")
    px = float(ds.meta.pixel_size_um)
    modes = [symmetry.check_mode(m, "--modes") for m in modes]
    scores: dict[tuple[str, str, int], list[float]] = {}
    for image, held, rest in dev_scenes(ds, names, scenes, "tta sweep", quiet):
        for n in counts:
            given = contacts.validate(input_subset(rest, n), image.shape[:2])
            for mode in modes:
                maps = {k: m.predict(image, given, px, tta=mode) for k, m in models.items()}
                if len(maps) > 1:
                    maps[ENSEMBLE] = np.mean(np.stack(list(maps.values())), axis=0)
                for label, depth in maps.items():
                    mae = heldout_metrics(depth, held)["mae"]
                    scores.setdefault((label, mode, n), []).append(mae)
    return {k: float(np.mean(v)) for k, v in scores.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("models", type=Path, nargs="+", help="exported .onnx model(s)")
    p.add_argument("--data", type=Path, nargs="+", required=True, help="dev dataset folder(s)")
    p.add_argument("--modes", nargs="+", default=list(symmetry.MODES))
    add_dev_arguments(p, [50, 150, 300])
    args = p.parse_args(argv)
    try:
        modes = [symmetry.check_mode(m, "--modes") for m in args.modes]
    except ValueError as exc:
        p.error(str(exc))
    models = {str(m): Predictor.open(m) for m in args.models}
    names = names_from(args.val_names_from, args.data)
    results = sweep(models, args.data, names, args.counts, args.scenes, modes, args.quiet)
    labels = [*models, *([ENSEMBLE] if len(models) > 1 else [])]
    head = " ".join(f"{n:>7d}" for n in args.counts)
    print(f"{'model':40s} {'mode':6s} {head}    mean")
    for label in labels:
        for mode in modes:
            row = [results[(label, mode, n)] for n in args.counts]
            cells = " ".join(f"{v:7.4f}" for v in row)
            print(f"{Path(label).name[:40]:40s} {mode:6s} {cells} {np.mean(row):7.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
