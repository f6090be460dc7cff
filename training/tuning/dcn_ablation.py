"""DCN ablation: a checkpoint with its deformable offsets forced to zero, on held-out contacts.

``python -m celldepth.training.tuning.dcn_ablation RUN/best.pt --data DIR [DIR…] [--counts 50 150
300]
[--scenes 12] [--iterations N] [--val-names-from RUN/config.json | dataset]`` runs the
checkpoint's torch network (celldepth.training.tuning.nspn_sweep.checkpoint_predictor: the engine's
pipeline, one pass, no correction) three ways on development scenes with the
held-out-contact protocol (celldepth.training.tuning.scenes; dense depth never read, test sets
refused):

- ``deformable``: as trained;
- ``zero-offsets``: every DeformConv2d's sampling offsets forced to 0 (each tap reads its
  regular grid position), the DCNv2 modulation mask kept;
- ``plain-conv``: offsets 0 and mask 1: an ordinary convolution with the layer's weights.

It prints the mean held-out-contact MAE (µm) per variant and count, the ratio to
``deformable``, and the mean |offset| (px) the deformable layers predicted. An ONNX model
cannot be switched this way (the offsets are inside its graph), hence the checkpoint.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch import nn

from celldepth.core import contacts
from celldepth.core.metrics import heldout_metrics
from celldepth.training.data.split import input_subset
from celldepth.training.modeling.deform import DeformConv2d
from celldepth.training.tuning.nspn_sweep import checkpoint_predictor, names_from
from celldepth.training.tuning.scenes import add_dev_arguments, dev_scenes, open_dev

VARIANTS = ("deformable", "zero-offsets", "plain-conv")


@contextmanager
def offsets(net: nn.Module, variant: str, record: list[float] | None = None) -> Iterator[int]:
    """Within the block, every DeformConv2d of ``net`` runs as ``variant`` (module doc);
    ``record`` collects each layer call's mean |offset| (px, before forcing). Yields the
    number of deformable layers."""
    if variant not in VARIANTS:
        raise ValueError(f"variant: must be one of {VARIANTS}, got {variant!r}")
    layers = [m for m in net.modules() if isinstance(m, DeformConv2d)]

    def hook(
        module: nn.Module, _: tuple[torch.Tensor, ...], raw: torch.Tensor, layer: DeformConv2d
    ) -> torch.Tensor:
        n_off = 2 * layer.k * layer.k
        if record is not None:
            record.append(float(raw[:, :n_off].abs().mean()))
        if variant == "deformable":
            return raw
        forced = raw.clone()
        forced[:, :n_off] = 0.0
        if variant == "plain-conv":
            forced[:, n_off:] = 0.0  # mask = 2·sigmoid(0) = 1
        return forced

    handles = [
        layer.offset_conv.register_forward_hook(partial(hook, layer=layer)) for layer in layers
    ]
    try:
        yield len(layers)
    finally:
        for h in handles:
            h.remove()


def ablate(
    ckpt: dict,
    data: Path | list[Path],
    counts: list[int],
    scenes: int = 12,
    names: list[str] | None = None,
    iterations: int | None = None,
    quiet: bool = False,
) -> tuple[dict[tuple[str, int], float], float]:
    """({(variant, count): mean held-out-contact MAE (µm)}, mean |offset| px as trained)."""
    ds = open_dev(data, "dcn_ablation")
    px = float(ds.meta.pixel_size_um)
    steps = iterations if iterations is not None else ckpt["model_config"].get("nspn_iterations")
    model = checkpoint_predictor(ckpt, int(steps if steps is not None else 6), ds.meta)
    net = model.session.net
    pool = names if names is not None else ckpt.get("val_names") or None
    scores: dict[tuple[str, int], list[float]] = {}
    magnitude: list[float] = []
    for image, held, rest in dev_scenes(ds, pool, scenes, "dcn ablation", quiet):
        for n in counts:
            given = contacts.validate(input_subset(rest, n), image.shape[:2])
            for variant in VARIANTS:
                rec = magnitude if variant == "deformable" else None
                with offsets(net, variant, rec):
                    depth = model.predict(image, given, px)
                scores.setdefault((variant, n), []).append(heldout_metrics(depth, held)["mae"])
    mean_offset = float(np.mean(magnitude)) if magnitude else float("nan")
    return {k: float(np.mean(v)) for k, v in scores.items()}, mean_offset


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument("--data", type=Path, nargs="+", required=True, help="dev dataset folder(s)")
    add_dev_arguments(p, [50, 150, 300])
    p.add_argument("--iterations", type=int, help="NSPN iterations (default: the checkpoint's)")
    args = p.parse_args(argv)
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    names = names_from(args.val_names_from, args.data)
    results, offset = ablate(
        ckpt, args.data, args.counts, args.scenes, names, args.iterations, args.quiet
    )
    print(f"mean |offset| of the deformable layers as trained: {offset:.3f} px")
    for n in args.counts:
        base = results[("deformable", n)]
        for variant in VARIANTS:
            mae = results[(variant, n)]
            print(
                f"{n:4d} input contacts, {variant:12s}: held-out-contact MAE {mae:.4f} µm "
                f"({mae / base:.3f} × deformable)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
