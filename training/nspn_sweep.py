"""Choose the NSPN iteration count to unroll at export, from contacts alone.

``python -m training.nspn_sweep RUN/best.pt --data DIR [--iterations 0 6 12 18]`` scores the
checkpoint on the validation scenes it records (``val_names``; else the last 12 of the
dataset) with the held-out-contact protocol: per scene 30 % of the contacts are held out, the
network gets ``--counts`` of the rest, and the MAE is taken at the held-out contacts (bilinear
sample of the map). Dense depth is never read, so this is safe on real rig data and never
touches a test set. Prints one line per (count, iterations).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from service.core import preprocess
from service.core.metrics import heldout_metrics
from training.dataset import Dataset
from training.export import build_from_checkpoint

HELDOUT_FRACTION = 0.3


def sweep(
    ckpt: dict,
    data: Path,
    iterations: list[int],
    counts: list[int],
    scenes: int = 12,
) -> dict[tuple[int, int], float]:
    """{(count, iterations): mean held-out-contact MAE (µm)} over the validation scenes."""
    ds = Dataset(data)
    names = [n for n in ckpt.get("val_names") or ds.names[-scenes:] if n in ds.names][:scenes]
    meta = ds.meta
    nets = {it: build_from_checkpoint(ckpt, "torch", it)[0] for it in iterations}
    scores: dict[tuple[int, int], list[float]] = {(n, it): [] for n in counts for it in iterations}
    for j, name in enumerate(names):
        pts = ds.contacts(name).points
        perm = np.random.default_rng(j).permutation(len(pts))
        cut = int(len(pts) * HELDOUT_FRACTION)
        held, rest = pts[perm[:cut]], pts[perm[cut:]]
        for n in counts:
            inputs = preprocess.network_inputs(
                ds.image(name), rest[:n], meta.tip_diameter_um, meta.pixel_size_um
            )
            padded, size = preprocess.pad_inputs(inputs)
            args = [torch.from_numpy(padded[k]) for k in preprocess.INPUT_NAMES]
            for it, net in nets.items():
                with torch.no_grad():
                    depth = net(*args)["depth"][0, 0].numpy()
                scores[(n, it)].append(heldout_metrics(preprocess.crop(depth, size), held)["mae"])
    return {k: float(np.mean(v)) for k, v in scores.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument("--data", type=Path, required=True, help="the training dataset")
    p.add_argument("--iterations", type=int, nargs="+", default=[0, 6, 12, 18])
    p.add_argument("--counts", type=int, nargs="+", default=[50, 150])
    p.add_argument("--scenes", type=int, default=12)
    args = p.parse_args(argv)
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    for (n, it), mae in sorted(
        sweep(ckpt, args.data, args.iterations, args.counts, args.scenes).items()
    ):
        print(f"{n:4d} input contacts, NSPN iterations {it:3d}: held-out-contact MAE {mae:.4f} µm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
