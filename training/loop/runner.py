"""State of one training run (rank-local): config, data and split, network, optimizer, step
counters; rank 0 writes everything. Built by celldepth.training.loop.trainer."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader

from celldepth.training.config import CONTACT_MODELS, TrainConfig, validate_config
from celldepth.training.data.run_data import open_run_data
from celldepth.training.data.samples import ContactSamples, SampleSpec, collate
from celldepth.training.export.weights import load_into
from celldepth.training.loop.losses import LossWeights, tip_disc_offsets
from celldepth.training.loop.schedule import EpochSampler, Plan, make_plan, samples_per_rank
from celldepth.training.modeling.build import build_for_training


def sample_spec(cfg: TrainConfig) -> SampleSpec:
    """The SampleSpec of a run's config (pixel size and tip already resolved)."""
    assert cfg.pixel_size_um and cfg.tip_diameter_um
    return SampleSpec(
        crop=cfg.crop,
        count_min=cfg.count_min,
        count_max=cfg.count_max,
        heldout_fraction=cfg.heldout_fraction,
        use_local=cfg.use_local,
        use_global=cfg.use_global,
        jitter_gain=cfg.jitter_gain,
        jitter_gamma=cfg.jitter_gamma,
        jitter_noise=cfg.jitter_noise,
        jitter_invert=cfg.jitter_invert,
        jitter_blur=cfg.jitter_blur,
        jitter_tone=cfg.jitter_tone,
        jitter_relief=cfg.jitter_relief,
        jitter_bandpass=cfg.jitter_bandpass,
        jitter_illum=cfg.jitter_illum,
        scale_range=(float(cfg.scale_range[0]), float(cfg.scale_range[1])),
        pixel_size_um=cfg.pixel_size_um,
        tip_diameter_um=cfg.tip_diameter_um,
    )


def contact_offsets(cfg: TrainConfig) -> tuple[tuple[int, int], ...] | None:
    """The loss's tip disc for ``contact_model: tip_max`` (None for "point")."""
    if cfg.contact_model not in CONTACT_MODELS:
        validate_config(cfg)  # raises, naming the field
    if cfg.contact_model == "point":
        return None
    assert cfg.pixel_size_um and cfg.tip_diameter_um
    return tip_disc_offsets(cfg.tip_diameter_um, cfg.pixel_size_um)


def loss_weights(cfg: TrainConfig) -> LossWeights:
    return LossWeights(
        cfg.w_heldout,
        cfg.w_init,
        cfg.w_aux,
        cfg.w_input,
        cfg.w_smooth,
        cfg.edge_alpha,
        contact_offsets(cfg),
        uncertainty=cfg.w_uncertainty,
        calib=cfg.w_calib,
    )


def load_last(out: Path) -> dict[str, Any] | None:
    """``OUT/last.pt`` (the whole training checkpoint), or None when there is none."""
    path = Path(out) / "last.pt"
    return torch.load(path, map_location="cpu", weights_only=False) if path.exists() else None


class Runner:
    """One run: ``cfg`` (pixel size and tip resolved from the data), ``data`` (datasets, stored
    split, records), ``model``/``net`` (DDP wrapper or the model), ``opt``, ``plan`` and the
    counters ``step``, ``epoch``, ``batch_in_epoch``, ``elapsed`` (s), ``best`` / ``best_step``.

    Built fresh; :meth:`start` then restores ``OUT/last.pt`` (``resume``) or loads the
    ``init`` weights, and wraps the model for DDP."""

    def __init__(
        self,
        cfg: TrainConfig,
        data: Sequence[Path],
        out: Path,
        *,
        resume: bool = False,
        init: Path | None = None,
    ) -> None:
        self.rank, self.world = int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))
        self.out, self.resume, self.init = Path(out), resume, init
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.device = self._init_distributed()
        torch.manual_seed(cfg.seed + self.rank)
        self.data = open_run_data(data, cfg.val_fraction)
        meta = self.data.dataset.meta
        self.cfg: TrainConfig = replace(
            cfg,
            pixel_size_um=cfg.pixel_size_um or float(meta.pixel_size_um),
            tip_diameter_um=cfg.tip_diameter_um or float(meta.tip_diameter_um),
        )
        self.spec = sample_spec(self.cfg)
        self.train_names, self.val_names = self.data.train_names, self.data.val_names
        if not self.train_names:
            raise ValueError("--data: the split files list no training scenes")
        self._build(self.cfg)

    def _build(self, cfg: TrainConfig) -> None:
        """Plan, network, optimizer, loss weights and fresh counters."""
        self.plan: Plan = make_plan(cfg, len(self.train_names), self.world)
        self.model, self.model_config = build_for_training(cfg)
        self.model.to(self.device)
        self.opt = torch.optim.AdamW(
            self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
        )
        self.weights = loss_weights(cfg)
        self.epoch, self.batch_in_epoch, self.step, self.elapsed = 0, 0, 0, 0.0
        self._last = time.perf_counter()
        self.best, self.best_step = math.inf, -1
        self.history: list[dict[str, Any]] = []
        self.net: nn.Module = self.model

    def start(self) -> None:
        """Restore ``OUT/last.pt`` (with ``resume``, when there is one) or load the ``init``
        weights; then wrap the model for DDP."""
        ckpt = load_last(self.out) if self.resume else None
        if ckpt:
            self._restore(ckpt)
        elif self.init:
            load_into(self.model, self.model_config, str(self.init))
        if self.world > 1:
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.net = nn.parallel.DistributedDataParallel(self.model, device_ids=ids)

    @property
    def data_records(self) -> list[dict[str, Any]]:
        return self.data.records

    def _init_distributed(self) -> torch.device:
        cuda = torch.cuda.is_available()
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if cuda else "gloo")
        if cuda:
            local = int(os.environ.get("LOCAL_RANK", 0))
            torch.cuda.set_device(local)
            return torch.device("cuda", local)
        return torch.device("cpu")

    def _restore(self, ckpt: dict[str, Any]) -> None:
        self.model.load_state_dict(ckpt["model"])
        self.opt.load_state_dict(ckpt["optimizer"])
        self.epoch, self.step = int(ckpt["epoch"]), int(ckpt["step"])
        self.batch_in_epoch = int(ckpt.get("batch_in_epoch", 0))
        self.elapsed, self.best = float(ckpt["elapsed_s"]), float(ckpt["best"])
        self.best_step = int(ckpt.get("best_step", -1))
        self.history = list(ckpt.get("history", []))
        torch.set_rng_state(ckpt["rng"]["torch"])
        if self.batch_in_epoch >= self.plan.per_epoch:
            self.epoch, self.batch_in_epoch = self.epoch + 1, 0

    def loader(self) -> DataLoader[dict[str, torch.Tensor]]:
        """The current epoch's batches from ``batch_in_epoch`` on
        (celldepth.training.loop.schedule)."""
        cfg = self.cfg
        samples = cfg.samples_per_epoch or len(self.train_names)
        ds = ContactSamples(self.data.dataset, self.train_names, self.spec, cfg.seed, samples)
        ds.set_epoch(self.epoch)
        sampler = EpochSampler(
            samples,
            cfg.seed,
            self.epoch,
            cfg.batch_size,
            self.batch_in_epoch,
            self.rank,
            self.world,
        )
        return DataLoader(
            ds,
            batch_size=cfg.batch_size,
            sampler=sampler,
            num_workers=cfg.num_workers,
            collate_fn=collate,
            drop_last=samples_per_rank(samples, self.world) >= cfg.batch_size,
        )

    def tick(self) -> None:
        """Add the wall time since the last tick (steps, data waits, validation) to elapsed."""
        now = time.perf_counter()
        self.elapsed += now - self._last
        self._last = now

    def out_of_time(self) -> bool:
        """Whether the optional wall-time cap is reached (all ranks agree under DDP)."""
        if not self.cfg.time_budget_min:
            return False
        over = self.elapsed >= 60.0 * float(self.cfg.time_budget_min)
        if self.world > 1:
            flag = torch.tensor([1.0 if over else 0.0], device=self.device)
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            over = bool(flag.item() > 0)
        return over
