"""What benchmarks/train_step.py times: a training run's step on a synthetic batch, with the
network's fast paths or the reference ones.

- :func:`bench_config`: the TrainConfig of training/configs/recipe.yaml's network and loss
  (width 24, crop 256, batch 8, NSPN 6, σ head, ``tip_max`` contacts at 0.293 µm/px, 0.5 µm tip);
- :class:`BenchRunner`: a :class:`~celldepth.training.loop.runner.Runner` without data (the
  run's network, AdamW, plan and loss weights), so the step timed is
  :func:`celldepth.training.loop.trainer.train_step` itself;
- :func:`synthetic_batch`: per sample a seeded synthetic frame (celldepth.bench.common), its
  contacts split as training splits them (30 % held out, the input set drawn to 30–400) and
  the network inputs made by celldepth.core.preprocess, collated as the DataLoader does;
- :func:`reference_paths` and :func:`default_layout`: the implementations the fast paths
  replaced, for an A/B in one process (deformable conv by explicit corner gather, SPP by direct
  5/9/13 pools, parameters and so maps in the default memory layout).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from celldepth.bench.common import synthetic_frame
from celldepth.core import preprocess
from celldepth.training.config import TrainConfig
from celldepth.training.data.samples import MAP_KEYS, collate, split_contacts
from celldepth.training.loop.runner import Runner
from celldepth.training.modeling import blocks, deform
from celldepth.training.modeling.build import build_from_config

CONTACTS_PER_FRAME = 620  # 30 % held out (186) leaves 434 ≥ count_max input contacts
PIXEL_SIZE_UM, TIP_DIAMETER_UM = 0.293, 0.5


def bench_config(batch: int = 8, crop: int = 256) -> TrainConfig:
    """recipe.yaml's network and loss on a batch of ``batch`` crops of ``crop`` px."""
    return TrainConfig(
        model_width=24,
        nspn_iterations=6,
        uncertainty=True,
        batch_size=batch,
        crop=crop,
        steps=1000,
        warmup_steps=100,
        contact_model="tip_max",
        pixel_size_um=PIXEL_SIZE_UM,
        tip_diameter_um=TIP_DIAMETER_UM,
    )


class BenchRunner(Runner):
    """A training run's state without data: Runner's own network, optimizer, plan and loss
    weights for ``cfg`` on the CPU; ``model_config`` (a checkpoint's dict) replaces the
    network (and its optimizer) by that variant."""

    def __init__(self, cfg: TrainConfig, model_config: dict[str, Any] | None = None) -> None:
        self.rank, self.world, self.device = 0, 1, torch.device("cpu")
        self.out, self.resume, self.init = Path("."), False, None
        self.cfg = cfg
        self.train_names, self.val_names = ["synthetic"] * cfg.batch_size, []
        self._build(cfg)
        if model_config is not None:
            self.model, self.model_config = build_from_config(model_config)
            self.net = self.model
            self.opt = torch.optim.AdamW(
                self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
            )


def synthetic_batch(cfg: TrainConfig, seed: int) -> dict[str, Tensor]:
    """A collated training batch (celldepth.training.data.samples.collate) of
    ``cfg.batch_size`` seeded synthetic crops of ``cfg.crop`` px with their contacts."""
    rng = np.random.default_rng(seed)
    assert cfg.pixel_size_um and cfg.tip_diameter_um
    items = []
    for i in range(cfg.batch_size):
        frame = synthetic_frame(CONTACTS_PER_FRAME, seed * 1000 + i, (cfg.crop, cfg.crop))
        counts = (cfg.count_min, cfg.count_max)
        given, held = split_contacts(frame.points, cfg.heldout_fraction, counts, rng)
        maps = preprocess.network_inputs(frame.image, given, cfg.tip_diameter_um, cfg.pixel_size_um)
        item = {k: torch.from_numpy(maps[k][0]) for k in MAP_KEYS}
        item["input_points"] = torch.from_numpy(given.astype(np.float32))
        item["held_points"] = torch.from_numpy(held.astype(np.float32))
        items.append(item)
    return collate(items)


def _direct_pools(x: Tensor, sizes: tuple[int, ...]) -> list[Tensor]:
    """SPP's pools as MaxPool2d(k, 1, k // 2) for each k (the implementation before the cascade)."""
    return [F.max_pool2d(x, k, 1, k // 2) for k in sizes]


@contextlib.contextmanager
def reference_paths() -> Iterator[None]:
    """While inside, the network runs the implementations the fast paths replaced: deformable
    conv by corner gather (deform_conv2d_torch) and SPP by direct pools. (The third, the
    default memory layout, is the network's own: :func:`default_layout`.)"""
    saved = deform.deform_conv2d_sampled, blocks.cascaded_max_pools
    deform.deform_conv2d_sampled = deform.deform_conv2d_torch
    blocks.cascaded_max_pools = _direct_pools
    try:
        yield
    finally:
        deform.deform_conv2d_sampled, blocks.cascaded_max_pools = saved


def default_layout(net: nn.Module) -> nn.Module:
    """``net`` with every parameter in the default (NCHW-contiguous) layout, as before the
    channels-last weights (celldepth.training.modeling.blocks); so its maps stay NCHW."""
    with torch.no_grad():
        for p in net.parameters():
            p.data = p.data.contiguous()
    return net
