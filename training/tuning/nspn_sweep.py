"""Choose the NSPN iteration count to unroll at export, from contacts alone.

``python -m celldepth.training.tuning.nspn_sweep RUN/best.pt --data DIR [DIR…] [--iterations 0 6 12
18]``
scores the checkpoint on the validation scenes it records (``val_names``; else the last 12 of the
dataset; ``--val-names-from RUN/config.json`` takes another run's, ``--val-names-from
dataset`` the dataset's first ``--scenes``) with the held-out-contact protocol
(celldepth.training.data.split.heldout_scenes): per scene 30 % of the contacts are held out, the
network
gets ``--counts`` of the rest, and the MAE is taken at the held-out contacts (bilinear sample
of the map). The checkpoint runs through the engine's pipeline (celldepth.runtime.predictor:
contacts validated, resampled to the model's pixel size and back, one pass, no correction),
with the pixel size, tip and preprocessing flags of its train_config. Dense depth is
never read and frozen test sets are refused (celldepth.training.tuning.scenes), so this is safe on
real
rig data and never touches a test set. Prints one line per
(count, iterations). Also how the bundled model was chosen (see its card).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from celldepth.core import contacts, preprocess
from celldepth.core.dataset import DatasetMeta
from celldepth.core.metrics import heldout_metrics
from celldepth.runtime.card import ModelCard
from celldepth.runtime.predictor import Predictor
from celldepth.training.data.split import input_subset
from celldepth.training.data.union import open_datasets
from celldepth.training.modeling.build import build_from_checkpoint
from celldepth.training.tuning.scenes import add_dev_arguments, dev_scenes, open_dev


class TorchSession:
    """A torch network behind ONNX Runtime's ``run`` interface, for
    celldepth.runtime.predictor.Predictor: feeds of float32 (1, 1, H, W) -> [depth (1, 1, H, W)]."""

    def __init__(self, net: torch.nn.Module) -> None:
        self.net = net

    def run(
        self, names: list[str], feed: dict[str, np.ndarray], options: object = None
    ) -> list[np.ndarray]:
        args = [torch.from_numpy(feed[k]) for k in preprocess.INPUT_NAMES]
        with torch.no_grad():
            return [self.net(*args)["depth"].numpy()]


def checkpoint_predictor(ckpt: dict, iterations: int, meta: DatasetMeta) -> Predictor:
    """The checkpoint's network (``iterations`` NSPN steps) run as the engine runs a model:
    pixel size, tip and preprocessing flags from its train_config (else the dataset's)."""
    net, _ = build_from_checkpoint(ckpt, "torch", iterations)
    train = ckpt.get("train_config") or {}
    card = ModelCard(
        name="checkpoint",
        version=str(ckpt.get("epoch", "0")),
        sha256="",
        path="",
        pixel_size_um=float(train.get("pixel_size_um") or meta.pixel_size_um),
        tip_diameter_um=float(train.get("tip_diameter_um") or meta.tip_diameter_um),
        use_local=bool(train.get("use_local", True)),
        use_global=bool(train.get("use_global", True)),
    )
    return Predictor(TorchSession(net), card)


def names_from(value: str | None, data: Path | list[Path]) -> list[str] | None:
    """``--val-names-from``: a run's config.json (its val_names), 'dataset' (all the data's
    names, in order) or None (the default scenes)."""
    if value == "dataset":
        return list(open_datasets(data).names)
    if value:
        return list(json.loads(Path(value).read_text())["val_names"])
    return None


def sweep(
    ckpt: dict,
    data: Path | list[Path],
    iterations: list[int],
    counts: list[int],
    scenes: int = 12,
    val_names: list[str] | None = None,
    quiet: bool = False,
) -> dict[tuple[int, int], float]:
    """{(count, iterations): mean held-out-contact MAE (µm)} over the validation scenes
    (``val_names`` if given, else the checkpoint's); a progress bar per scene unless quiet."""
    ds = open_dev(data, "nspn_sweep")
    px = float(ds.meta.pixel_size_um)
    models = {it: checkpoint_predictor(ckpt, it, ds.meta) for it in iterations}
    scores: dict[tuple[int, int], list[float]] = {(n, it): [] for n in counts for it in iterations}
    pool = val_names if val_names is not None else ckpt.get("val_names") or None
    for image, held, rest in dev_scenes(ds, pool, scenes, "nspn sweep", quiet):
        for n in counts:
            given = contacts.validate(input_subset(rest, n), image.shape[:2])
            for it, model in models.items():
                depth = model.predict(image, given, px)
                scores[(n, it)].append(heldout_metrics(depth, held)["mae"])
    return {k: float(np.mean(v)) for k, v in scores.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument(
        "--data", type=Path, nargs="+", required=True, help="the training dataset folder(s)"
    )
    p.add_argument("--iterations", type=int, nargs="+", default=[0, 6, 12, 18])
    add_dev_arguments(p, [50, 150])
    args = p.parse_args(argv)
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    names = names_from(args.val_names_from, args.data)
    results = sweep(ckpt, args.data, args.iterations, args.counts, args.scenes, names, args.quiet)
    for (n, it), mae in sorted(results.items()):
        print(f"{n:4d} input contacts, NSPN iterations {it:3d}: held-out-contact MAE {mae:.4f} µm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
