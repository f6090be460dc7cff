"""Choose the NSPN iteration count to unroll at export, from contacts alone.

``python -m training.tuning.nspn_sweep RUN/best.pt --data DIR [DIR…] [--iterations 0 6 12 18]``
scores the checkpoint on the validation scenes it records (``val_names``; else the last 12 of the
dataset; ``--val-names-from RUN/config.json`` takes another run's, ``--val-names-from
dataset`` the dataset's first ``--scenes``) with the held-out-contact protocol: per scene 30 %
of the contacts are held out, the network gets ``--counts`` of the rest, and the MAE is taken
at the held-out contacts (bilinear sample of the map). A dataset at another pixel size is
resampled to the model's and back, as the engine does (service.core.rescale). Dense depth is
never read, so this is safe on real rig data and never touches a test set. Prints one line per
(count, iterations). Also how the bundled model was chosen (see its card).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from service.core import preprocess, rescale
from service.core.metrics import heldout_metrics
from training.data.union import open_datasets
from training.export.onnx import build_from_checkpoint

HELDOUT_FRACTION = 0.3


def heldout_scenes(
    ds: Any, names: list[str] | None, scenes: int
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(image, held (M, 3), rest (N, 3)) per validation scene: the first ``scenes`` of
    ``names`` that ``ds`` has (else its last ``scenes``); scene j's contacts are split by a
    permutation seeded with j, HELDOUT_FRACTION of them held out."""
    pool = names if names is not None else ds.names[-scenes:]
    for j, name in enumerate([n for n in pool if n in ds.names][:scenes]):
        pts = ds.contacts(name).points
        perm = np.random.default_rng(j).permutation(len(pts))
        cut = int(len(pts) * HELDOUT_FRACTION)
        yield ds.image(name), pts[perm[:cut]], pts[perm[cut:]]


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
) -> dict[tuple[int, int], float]:
    """{(count, iterations): mean held-out-contact MAE (µm)} over the validation scenes
    (``val_names`` if given, else the checkpoint's)."""
    ds = open_datasets(data)
    meta = ds.meta
    model_px = float((ckpt.get("train_config") or {}).get("pixel_size_um") or meta.pixel_size_um)
    nets = {it: build_from_checkpoint(ckpt, "torch", it)[0] for it in iterations}
    scores: dict[tuple[int, int], list[float]] = {(n, it): [] for n in counts for it in iterations}
    pool = val_names if val_names is not None else ckpt.get("val_names") or None
    for image, held, rest in heldout_scenes(ds, pool, scenes):
        for n in counts:
            img, given = rescale.to_model_scale(image, rest[:n], meta.pixel_size_um, model_px)
            inputs = preprocess.network_inputs(img, given, meta.tip_diameter_um, model_px)
            padded, size = preprocess.pad_inputs(inputs)
            args = [torch.from_numpy(padded[k]) for k in preprocess.INPUT_NAMES]
            for it, net in nets.items():
                with torch.no_grad():
                    depth = net(*args)["depth"][0, 0].numpy()
                depth = rescale.from_model_scale(preprocess.crop(depth, size), image.shape[:2])
                scores[(n, it)].append(heldout_metrics(depth, held)["mae"])
    return {k: float(np.mean(v)) for k, v in scores.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument(
        "--data", type=Path, nargs="+", required=True, help="the training dataset folder(s)"
    )
    p.add_argument("--iterations", type=int, nargs="+", default=[0, 6, 12, 18])
    p.add_argument("--counts", type=int, nargs="+", default=[50, 150])
    p.add_argument("--scenes", type=int, default=12)
    p.add_argument(
        "--val-names-from",
        help="a run's config.json whose val_names to score, or 'dataset' (its first --scenes)",
    )
    args = p.parse_args(argv)
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    names = names_from(args.val_names_from, args.data)
    results = sweep(ckpt, args.data, args.iterations, args.counts, args.scenes, names)
    for (n, it), mae in sorted(results.items()):
        print(f"{n:4d} input contacts, NSPN iterations {it:3d}: held-out-contact MAE {mae:.4f} µm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
