"""`celldepth-train train`: weakly-supervised training from contacts only.

Reads DATA (the on-disk dataset format; ``depth/`` is never read), writes into RUN:
``last.pt`` (every epoch), ``best.pt`` (lowest validation held-out-contact MAE on a seeded
validation split of the *training* folder), ``metrics.jsonl`` (one line per epoch),
``config.json``, ``curves.png`` and ``examples.png``. Under ``torchrun`` (env RANK /
WORLD_SIZE) it runs DDP: nccl on CUDA, gloo on CPU, a DistributedSampler, rank-0 logging.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, DistributedSampler
from tqdm import tqdm

from training.config import (
    CONTACT_MODELS,
    TrainConfig,
    build_config,
    load_config_file,
    validate_config,
)
from training.data.samples import ContactSamples, SampleSpec, collate, validation_items
from training.data.split import split_scenes
from training.loop.epoch_end import finish_epoch
from training.loop.losses import LossWeights, tip_disc_offsets, weak_supervision_loss
from training.modeling.build import build_for_training


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        help="dataset folder(s) (images/, contacts/); several are read as one (LABEL:NAME)",
    )
    p.add_argument("--out", required=True, help="run folder for checkpoints, logs, plots")
    p.add_argument("--config", help="YAML or JSON file of TrainConfig fields")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument("--init", help="start from this checkpoint's weights (fine-tuning)")
    p.add_argument("--arch", choices=["celldepth", "unet"])
    p.add_argument("--no-local-aug", action="store_true", help="ablation: no local spread input")
    p.add_argument("--no-global-aug", action="store_true", help="ablation: no global fill input")
    p.add_argument("--no-refine", action="store_true", help="ablation: no NSPN refinement")
    p.add_argument("--model-width", type=int)
    p.add_argument("--time-budget-min", type=float, help="stop (and decay LR) by this wall time")
    p.add_argument("--val-fraction", type=float)
    p.add_argument("--crop", type=int)
    p.add_argument("--samples-per-epoch", type=int)
    p.add_argument("--num-workers", type=int)
    p.add_argument("--threads", type=int, help="torch intra-op threads")
    p.add_argument(
        "--contact-model",
        choices=CONTACT_MODELS,
        help="how the loss reads the map at a contact (see training.loop.losses)",
    )


def config_from_args(args: argparse.Namespace, base: dict[str, Any] | None = None) -> TrainConfig:
    """TrainConfig from defaults < ``base`` (checkpoint) < config file < flags."""
    values = dict(base or {})
    if args.config:
        values.update(load_config_file(args.config))
    flags = {k: getattr(args, k, None) for k in vars(args)}
    for flag, key in (
        ("no_local_aug", "use_local"),
        ("no_global_aug", "use_global"),
        ("no_refine", "refine"),
    ):
        flags[key] = False if flags.pop(flag, False) else None
    return build_config(values, flags)


def lr_factor(cfg: TrainConfig, progress: float) -> float:
    """LR multiplier at ``progress`` in [0, 1] (max of step and wall-time fractions)."""
    p = min(max(progress, 0.0), 1.0)
    if cfg.schedule == "constant":
        return 1.0
    if p < cfg.warmup_fraction:
        return max(p / cfg.warmup_fraction, 0.02)
    q = (p - cfg.warmup_fraction) / max(1.0 - cfg.warmup_fraction, 1e-9)
    if cfg.schedule == "onecycle":
        return max(1.0 - q, 0.01)
    return 0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * q))


class Runner:
    """State of one training run (rank-local); rank 0 writes everything."""

    def __init__(self, args: argparse.Namespace) -> None:
        from training.data.union import open_datasets

        self.rank, self.world = int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))
        self.out = Path(args.out)
        ckpt = self._load_last() if args.resume else None
        self.cfg = config_from_args(args, ckpt["train_config"] if ckpt else None)
        cfg = self.cfg
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.device = self._init_distributed()
        torch.manual_seed(cfg.seed + self.rank)
        self.dataset = open_datasets(args.data)
        meta = self.dataset.meta
        cfg.pixel_size_um = cfg.pixel_size_um or float(meta.pixel_size_um)
        cfg.tip_diameter_um = cfg.tip_diameter_um or float(meta.tip_diameter_um)
        self.spec = SampleSpec(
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
            scale_range=(float(cfg.scale_range[0]), float(cfg.scale_range[1])),
            pixel_size_um=cfg.pixel_size_um,
            tip_diameter_um=cfg.tip_diameter_um,
        )
        self.train_names, self.val_names = split_scenes(
            list(self.dataset.names), cfg.val_fraction, cfg.seed
        )
        self.model, self.model_config = build_for_training(cfg)
        self.model.to(self.device)
        self.opt = torch.optim.AdamW(
            self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
        )
        self.weights = LossWeights(
            cfg.w_heldout,
            cfg.w_init,
            cfg.w_aux,
            cfg.w_input,
            cfg.w_smooth,
            cfg.edge_alpha,
            contact_offsets(cfg),
        )
        self.epoch, self.step, self.elapsed = 0, 0, 0.0
        self._last = time.perf_counter()
        self.best = math.inf
        self.history: list[dict[str, Any]] = []
        if ckpt:
            self._restore(ckpt)
        elif getattr(args, "init", None):
            init = torch.load(args.init, map_location="cpu", weights_only=False)
            self.model.load_state_dict(init["model"])
        self.net: nn.Module = self.model
        if self.world > 1:
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.net = nn.parallel.DistributedDataParallel(self.model, device_ids=ids)

    def _load_last(self) -> dict[str, Any] | None:
        path = self.out / "last.pt"
        return torch.load(path, map_location="cpu", weights_only=False) if path.exists() else None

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
        self.epoch, self.step = int(ckpt["epoch"]) + 1, int(ckpt["step"])
        self.elapsed, self.best = float(ckpt["elapsed_s"]), float(ckpt["best"])
        self.history = list(ckpt.get("history", []))
        torch.set_rng_state(ckpt["rng"]["torch"])

    def loader(self) -> tuple[DataLoader[dict[str, torch.Tensor]], ContactSamples]:
        cfg = self.cfg
        ds = ContactSamples(
            self.dataset, self.train_names, self.spec, seed=cfg.seed, length=cfg.samples_per_epoch
        )
        ds.set_epoch(self.epoch)
        sampler: DistributedSampler[dict[str, torch.Tensor]] | None = None
        if self.world > 1:
            sampler = DistributedSampler(ds, self.world, self.rank, shuffle=True, seed=cfg.seed)
            sampler.set_epoch(self.epoch)
        loader = DataLoader(
            ds,
            batch_size=cfg.batch_size,
            shuffle=sampler is None,
            sampler=sampler,
            num_workers=cfg.num_workers,
            collate_fn=collate,
            drop_last=len(ds) >= cfg.batch_size * self.world,
            generator=torch.Generator().manual_seed(cfg.seed + self.epoch),
        )
        return loader, ds

    def tick(self) -> None:
        """Add the wall time since the last tick (steps, data waits, validation) to elapsed."""
        now = time.perf_counter()
        self.elapsed += now - self._last
        self._last = now

    def progress(self, total_steps: int) -> float:
        p = self.step / max(total_steps, 1)
        if self.cfg.time_budget_min:
            p = max(p, self.elapsed / (60.0 * self.cfg.time_budget_min))
        return p

    def out_of_time(self) -> bool:
        over = bool(self.cfg.time_budget_min) and self.elapsed >= 60.0 * float(
            self.cfg.time_budget_min or 0
        )
        if self.world > 1:
            flag = torch.tensor([1.0 if over else 0.0], device=self.device)
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            over = bool(flag.item() > 0)
        return over


def contact_offsets(cfg: TrainConfig) -> tuple[tuple[int, int], ...] | None:
    """The loss's tip disc for ``contact_model: tip_max`` (None for "point")."""
    if cfg.contact_model not in CONTACT_MODELS:
        validate_config(cfg)  # raises, naming the field
    if cfg.contact_model == "point":
        return None
    assert cfg.pixel_size_um and cfg.tip_diameter_um
    return tip_disc_offsets(cfg.tip_diameter_um, cfg.pixel_size_um)


def _data_record(data: str | list[str]) -> str | list[str]:
    """config.json's "data": the folder, or the list of folders read as one."""
    if isinstance(data, str):
        return data
    return str(data[0]) if len(data) == 1 else [str(d) for d in data]


def train_epoch(
    r: Runner, loader: DataLoader[dict[str, torch.Tensor]], total_steps: int
) -> dict[str, float]:
    """One pass over ``loader``; returns the mean of each loss part."""
    r.net.train()
    sums: dict[str, float] = {}
    n = 0
    bar = tqdm(loader, desc=f"epoch {r.epoch}", disable=r.rank != 0, leave=False)
    for batch in bar:
        for g in r.opt.param_groups:
            g["lr"] = r.cfg.lr * lr_factor(r.cfg, r.progress(total_steps))
        batch = {k: v.to(r.device) for k, v in batch.items()}
        out = r.net(batch["image"], batch["sparse"], batch["weight"], batch["fill"])
        loss, parts = weak_supervision_loss(out, batch, r.weights)
        r.opt.zero_grad(set_to_none=True)
        loss.backward()
        if r.cfg.grad_clip:
            nn.utils.clip_grad_norm_(r.model.parameters(), r.cfg.grad_clip)
        r.opt.step()
        r.step += 1
        r.tick()
        n += 1
        for k, v in parts.items():
            sums[k] = sums.get(k, 0.0) + v
        bar.set_postfix(loss=f"{parts['loss']:.3f}", held=f"{parts['heldout_l1']:.3f}")
        if r.out_of_time():
            break
    return {k: v / max(n, 1) for k, v in sums.items()}


def run(args: argparse.Namespace) -> int:
    r = Runner(args)
    cfg = r.cfg
    if r.rank == 0:
        r.out.mkdir(parents=True, exist_ok=True)
        (r.out / "config.json").write_text(
            json.dumps(
                {
                    "train_config": cfg.to_dict(),
                    "model_config": r.model_config,
                    "data": _data_record(args.data),
                    "val_names": r.val_names,
                },
                indent=1,
            )
        )
    val_items = []
    if r.rank == 0 and r.val_names:
        val_names = r.val_names[: cfg.val_max_scenes]
        val_items = validation_items(r.dataset, val_names, cfg.val_counts, r.spec, cfg.seed)
    per_epoch = math.ceil((cfg.samples_per_epoch or len(r.train_names)) / cfg.batch_size / r.world)
    total_steps = per_epoch * cfg.epochs
    while r.epoch < cfg.epochs and not r.out_of_time():
        loader, _ = r.loader()
        parts = train_epoch(r, loader, total_steps)
        if r.rank == 0:
            finish_epoch(r, parts, val_items)
        if r.world > 1:
            dist.barrier()
        r.tick()
        r.epoch += 1
    if r.world > 1:
        dist.destroy_process_group()
    return 0
