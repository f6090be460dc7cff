"""`celldepth-train train`: weakly-supervised training from contacts only, step by step.

Reads DATA (the on-disk dataset format; ``depth/`` is never read) with each folder's stored
``split.json`` (training.data.split_file: validation scenes are the folder's, never drawn by
the run's seed), and makes ``steps`` optimizer steps on a schedule that counts steps
(training.loop.schedule). Every ``eval_every`` steps and at the last one it validates and
writes into RUN: ``last.pt``, ``best.pt`` (lowest validation held-out-contact MAE),
``metrics.jsonl`` (one line per evaluation point), ``curves.png``, ``examples.png``; at the
start ``config.json`` (config, model config, data folders with their content and split
hashes, validation names), at the end ``summary.json`` (steps made, ``stopped_by``). Under
``torchrun`` (env RANK / WORLD_SIZE) it runs DDP: nccl on CUDA, gloo on CPU, rank-0 logging.
``--distill-tta MODE --distill-teacher CKPT`` adds the one-pass distillation term
(training.loop.distill).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from tqdm import tqdm

from training.config import CONTACT_MODELS, TrainConfig, build_config, load_config_file
from training.data.run_data import spread
from training.data.samples import validation_items
from training.loop.checkpoints import evaluation_point
from training.loop.distill import distill_term
from training.loop.losses import weak_supervision_loss
from training.loop.runner import Runner, contact_offsets
from training.loop.schedule import lr_factor

__all__ = ["add_arguments", "config_from_args", "contact_offsets", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        help="dataset folder(s) (images/, contacts/, split.json); several are read as one",
    )
    p.add_argument("--out", required=True, help="run folder for checkpoints, logs, plots")
    p.add_argument("--config", help="YAML or JSON file of TrainConfig fields")
    p.add_argument("--steps", type=int, help="optimizer steps of the run (the schedule's length)")
    p.add_argument("--epochs", type=int, help="used only without steps: epochs × steps/epoch")
    p.add_argument("--warmup-steps", type=int)
    p.add_argument("--eval-every", type=int, help="validate and keep the best every K steps")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument("--init", help="start from these weights: NAME.pt (export) or RUN/best.pt")
    p.add_argument("--arch", choices=["celldepth", "unet"])
    p.add_argument("--no-local-aug", action="store_true", help="ablation: no local spread input")
    p.add_argument("--no-global-aug", action="store_true", help="ablation: no global fill input")
    p.add_argument("--no-refine", action="store_true", help="ablation: no NSPN refinement")
    p.add_argument("--model-width", type=int)
    p.add_argument(
        "--time-budget-min",
        type=float,
        help="safety cap: stop after this wall time (recorded; such a run is not reproducible)",
    )
    p.add_argument("--val-fraction", type=float, help="split of a folder without split.json")
    p.add_argument("--crop", type=int)
    p.add_argument("--samples-per-epoch", type=int)
    p.add_argument("--num-workers", type=int)
    p.add_argument("--threads", type=int, help="torch intra-op threads")
    p.add_argument(
        "--contact-model",
        choices=CONTACT_MODELS,
        help="how the loss reads the map at a contact (see training.loop.losses)",
    )
    p.add_argument(
        "--distill-tta",
        choices=["none", "hflip", "flip4", "d4"],
        help="pull the one-pass output towards this ensemble of --distill-teacher",
    )
    p.add_argument("--distill-teacher", help="frozen teacher: checkpoint or exported NAME.pt")
    p.add_argument("--w-distill", type=float, help="weight of the distillation term")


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


def _data_record(data: str | list[str]) -> str | list[str]:
    """config.json's "data": the folder, or the list of folders read as one."""
    if isinstance(data, str):
        return data
    return str(data[0]) if len(data) == 1 else [str(d) for d in data]


def train_step(r: Runner, batch: dict[str, torch.Tensor]) -> dict[str, float]:
    """One optimizer step at the schedule's learning rate; returns the loss parts."""
    r.net.train()  # validation leaves the model in eval mode
    for g in r.opt.param_groups:
        g["lr"] = r.cfg.lr * lr_factor(r.cfg, r.step, r.plan)
    batch = {k: v.to(r.device) for k, v in batch.items()}
    out = r.net(batch["image"], batch["sparse"], batch["weight"], batch["fill"])
    loss, parts = weak_supervision_loss(out, batch, r.weights)
    if r.teacher is not None:  # one pass pulled towards the teacher's ensemble
        term = distill_term(out["depth"], r.teacher, batch, r.cfg.distill_tta)
        loss = loss + r.cfg.w_distill * term
        parts = {**parts, "distill_l1": term.item(), "loss": loss.item()}
    r.opt.zero_grad(set_to_none=True)
    loss.backward()
    if r.cfg.grad_clip:
        nn.utils.clip_grad_norm_(r.model.parameters(), r.cfg.grad_clip)
    r.opt.step()
    r.step += 1
    r.batch_in_epoch += 1
    r.tick()
    return parts


class Interval:
    """Mean of the loss parts since the last evaluation point."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.n = 0

    def add(self, parts: dict[str, float]) -> None:
        self.n += 1
        for k, v in parts.items():
            self.sums[k] = self.sums.get(k, 0.0) + v

    def mean(self) -> dict[str, float]:
        out = {k: v / max(self.n, 1) for k, v in self.sums.items()}
        self.sums, self.n = {}, 0
        return out


def write_config(r: Runner, args: argparse.Namespace) -> None:
    """RUN/config.json: what defines the run (rank 0)."""
    r.out.mkdir(parents=True, exist_ok=True)
    record = {
        "train_config": r.cfg.to_dict(),
        "model_config": r.model_config,
        "plan": r.plan.__dict__,
        "data": _data_record(args.data),
        "training_data": r.data.records,
        "init": r.init,
        "val_names": r.val_names,
    }
    (r.out / "config.json").write_text(json.dumps(record, indent=1))


def train_loop(r: Runner, val_items: list[dict[str, Any]]) -> str:
    """Steps until the plan's total or the wall-time cap; returns what stopped the run."""
    interval = Interval()
    stopped_by = "steps"
    while r.step < r.plan.total:
        bar = tqdm(r.loader(), desc=f"epoch {r.epoch}", disable=r.rank != 0, leave=False)
        for batch in bar:
            parts = train_step(r, batch)
            interval.add(parts)
            bar.set_postfix(loss=f"{parts['loss']:.3f}", held=f"{parts['heldout_l1']:.3f}")
            over = r.out_of_time()
            stopped_by = "time_budget" if over and r.step < r.plan.total else stopped_by
            if r.step % r.plan.eval_every == 0 or r.step == r.plan.total or over:
                extra = {"stopped_by": stopped_by} if r.step == r.plan.total or over else {}
                if r.rank == 0:
                    evaluation_point(r, interval.mean(), val_items, extra)
                if r.world > 1:
                    dist.barrier()
            if r.step >= r.plan.total or over:
                break
        if stopped_by == "time_budget":
            break
        if r.batch_in_epoch >= r.plan.per_epoch:
            r.epoch, r.batch_in_epoch = r.epoch + 1, 0
    return stopped_by


def run(args: argparse.Namespace) -> int:
    r = Runner(args, config_from_args)
    cfg = r.cfg
    val_items: list[dict[str, Any]] = []
    if r.rank == 0:
        write_config(r, args)
        if not args.resume:  # a fresh run in a used folder starts a fresh log
            (r.out / "metrics.jsonl").unlink(missing_ok=True)
        names = spread(r.val_names, cfg.val_max_scenes)
        val_items = validation_items(r.data.dataset, names, cfg.val_counts, r.spec, cfg.val_seed)
    stopped_by = train_loop(r, val_items)
    if r.rank == 0:
        summary = {
            "steps_planned": r.plan.total,
            "steps_done": r.step,
            "stopped_by": stopped_by,
            "reproducible": stopped_by == "steps",
            "best_val_mae": r.best if math.isfinite(r.best) else None,
            "best_step": r.best_step,
            "elapsed_s": round(r.elapsed, 1),
        }
        (r.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    if r.world > 1:
        dist.destroy_process_group()
    return 0
