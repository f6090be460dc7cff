"""The training stage: ``train(cfg, data, out)`` -> :class:`TrainResult`.

Reads DATA (the on-disk dataset format; ``depth/`` is never read) with each folder's stored
``split.json`` and makes ``cfg.steps`` optimizer steps on a schedule that counts steps
(celldepth.training.loop.schedule); evaluation, checkpointing and distillation are hooks
(celldepth.training.loop.hooks, :func:`~celldepth.training.loop.hooks.default_hooks` unless given).
Writes into
OUT at the start ``config.json`` (config, model config, data folders with their content and
split hashes, validation names) and at the end ``summary.json`` (steps made, ``stopped_by``);
the hooks write ``last.pt``, ``best.pt``, ``metrics.jsonl`` and the plots. Under ``torchrun``
(env RANK / WORLD_SIZE) it runs DDP: nccl on CUDA, gloo on CPU, rank-0 files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from tqdm import tqdm

from celldepth.training.config import TrainConfig
from celldepth.training.loop.hooks import Hook, StepInfo, default_hooks
from celldepth.training.loop.losses import weak_supervision_loss
from celldepth.training.loop.runner import Runner, load_last
from celldepth.training.loop.schedule import lr_factor


@dataclass(frozen=True)
class TrainResult:
    """A finished run: its folder, steps planned and made, what stopped it, the best
    validation MAE (µm) and its step, wall time (s), the training data records."""

    out: Path
    steps_planned: int
    steps_done: int
    stopped_by: str
    best_val_mae: float | None
    best_step: int
    elapsed_s: float
    training_data: list[dict[str, Any]]

    @property
    def best(self) -> Path:
        return self.out / "best.pt"

    @property
    def last(self) -> Path:
        return self.out / "last.pt"

    def summary(self) -> dict[str, Any]:
        """``summary.json``: a run stopped by the wall-time cap is not reproducible (one
        stopped by patience is: the rule counts evaluation points, not time)."""
        return {
            "steps_planned": self.steps_planned,
            "steps_done": self.steps_done,
            "stopped_by": self.stopped_by,
            "reproducible": self.stopped_by in ("steps", "patience"),
            "best_val_mae": self.best_val_mae,
            "best_step": self.best_step,
            "elapsed_s": self.elapsed_s,
        }


def resumed_values(out: Path) -> dict[str, Any] | None:
    """The TrainConfig fields stored in ``OUT/last.pt`` (what a resumed run starts from, below
    its config file and flags), or None when OUT has no checkpoint."""
    ckpt = load_last(out)
    return dict(ckpt["train_config"]) if ckpt else None


def train(
    cfg: TrainConfig,
    data: Sequence[Path],
    out: Path,
    *,
    init: Path | None = None,
    resume: bool = False,
    hooks: Sequence[Hook] | None = None,
) -> TrainResult:
    """Train on the folders ``data`` into ``out``; ``init``: start from these weights
    (``NAME.pt`` or a checkpoint); ``resume``: continue from ``OUT/last.pt``."""
    r = Runner(cfg, data, out, resume=resume, init=init)
    run_hooks = default_hooks(r.cfg) if hooks is None else list(hooks)
    for h in run_hooks:
        h.before_train(r)
    r.start()
    if r.rank == 0:
        write_config(r, data)
    stopped_by = train_loop(r, run_hooks)
    for h in run_hooks:
        h.after_train(r, stopped_by)
    result = TrainResult(
        out=r.out,
        steps_planned=r.plan.total,
        steps_done=r.step,
        stopped_by=stopped_by,
        best_val_mae=r.best if math.isfinite(r.best) else None,
        best_step=r.best_step,
        elapsed_s=round(r.elapsed, 1),
        training_data=r.data.records,
    )
    if r.rank == 0:
        (r.out / "summary.json").write_text(json.dumps(result.summary(), indent=1) + "\n")
    if r.world > 1:
        dist.destroy_process_group()
    return result


def write_config(r: Runner, data: Sequence[Path]) -> None:
    """OUT/config.json: what defines the run (rank 0)."""
    r.out.mkdir(parents=True, exist_ok=True)
    folders = [str(d) for d in data]
    record = {
        "train_config": r.cfg.to_dict(),
        "model_config": r.model_config,
        "plan": r.plan.__dict__,
        "data": folders[0] if len(folders) == 1 else folders,
        "training_data": r.data.records,
        "init": None if r.init is None else str(r.init),
        "val_names": r.val_names,
    }
    (r.out / "config.json").write_text(json.dumps(record, indent=1))


def train_step(
    r: Runner, batch: dict[str, torch.Tensor], hooks: Sequence[Hook] = ()
) -> dict[str, float]:
    """One optimizer step at the schedule's learning rate, the hooks' loss terms added;
    returns the loss parts."""
    r.net.train()  # validation leaves the model in eval mode
    for g in r.opt.param_groups:
        g["lr"] = r.cfg.lr * lr_factor(r.cfg, r.step, r.plan)
    batch = {k: v.to(r.device) for k, v in batch.items()}
    out = r.net(batch["image"], batch["sparse"], batch["weight"], batch["fill"])
    loss, parts = weak_supervision_loss(out, batch, r.weights)
    for h in hooks:
        term = h.loss_term(r, out, batch)
        if term is not None:
            loss = loss + term[0]
            parts = {**parts, **term[1], "loss": loss.item()}
    r.opt.zero_grad(set_to_none=True)
    loss.backward()
    if r.cfg.grad_clip:
        nn.utils.clip_grad_norm_(r.model.parameters(), r.cfg.grad_clip)
    r.opt.step()
    r.step += 1
    r.batch_in_epoch += 1
    r.tick()
    return parts


def out_of_patience(r: Runner) -> bool:
    """Whether ``cfg.patience`` evaluation points have passed without a better validation
    MAE (rank 0 decides, every rank agrees under DDP)."""
    if not r.cfg.patience:
        return False
    waited = (r.step - r.best_step) // max(r.plan.eval_every, 1)
    stop = r.best_step >= 0 and waited >= r.cfg.patience
    if r.world > 1:
        flag = torch.tensor([1.0 if stop and r.rank == 0 else 0.0], device=r.device)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        stop = bool(flag.item() > 0)
    return stop


def train_loop(r: Runner, hooks: Sequence[Hook]) -> str:
    """Steps until the plan's total, the patience rule or the wall-time cap; returns what
    stopped the run."""
    stopped_by = "steps"
    while r.step < r.plan.total:
        bar = tqdm(r.loader(), desc=f"epoch {r.epoch}", disable=r.rank != 0, leave=False)
        for batch in bar:
            parts = train_step(r, batch, hooks)
            bar.set_postfix(loss=f"{parts['loss']:.3f}", held=f"{parts['heldout_l1']:.3f}")
            over = r.out_of_time()
            stopped_by = "time_budget" if over and r.step < r.plan.total else stopped_by
            last = r.step == r.plan.total or over
            evaluate = r.step % r.plan.eval_every == 0 or last
            info = StepInfo(parts, evaluate, stopped_by if last else None)
            for h in hooks:
                h.after_step(r, info)
            if evaluate and r.world > 1:
                dist.barrier()
            if evaluate and not last and out_of_patience(r):
                stopped_by = "patience"
                break
            if r.step >= r.plan.total or over:
                break
        if stopped_by in ("time_budget", "patience"):
            break
        if r.batch_in_epoch >= r.plan.per_epoch:
            r.epoch, r.batch_in_epoch = r.epoch + 1, 0
    return stopped_by
