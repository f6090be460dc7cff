"""Hooks of the training loop (after Detectron2's ``HookBase``): evaluation, checkpointing and
distillation are hooks; the loop (celldepth.training.loop.trainer) only steps.

The loop calls, on every rank: ``before_train(r)`` once, before the run is restored from
``last.pt`` (so a hook's own setup draws from the seeded RNG the same way on a fresh and on a
resumed run); ``loss_term(r, out, batch)`` at each step, whose term is added to the loss;
``after_step(r, step)`` after each optimizer step; ``after_train(r, stopped_by)`` at the end.
A hook that writes files does so on rank 0 only.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from celldepth.training.config import TrainConfig
from celldepth.training.data.run_data import spread
from celldepth.training.data.samples import validation_items
from celldepth.training.loop.checkpoints import log_point, save_point
from celldepth.training.loop.distill import distill_term, load_teacher
from celldepth.training.loop.runner import Runner

Term = tuple[torch.Tensor, dict[str, float]]


@dataclass(frozen=True)
class StepInfo:
    """One finished optimizer step: its loss ``parts``, whether it is an evaluation point
    (every ``eval_every`` steps and the last) and, at the last step, what stopped the run."""

    parts: dict[str, float]
    evaluate: bool
    stopped_by: str | None = None


class Hook:
    """A training-loop hook; every method does nothing unless overridden."""

    def before_train(self, r: Runner) -> None:
        return None

    def loss_term(
        self, r: Runner, out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]
    ) -> Term | None:
        """(term added to the loss, its parts for the log), or None."""
        return None

    def after_step(self, r: Runner, step: StepInfo) -> None:
        return None

    def after_train(self, r: Runner, stopped_by: str) -> None:
        return None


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


class EvalHook(Hook):
    """Validation on the stored split's scenes at every evaluation point (rank 0): a
    metrics.jsonl line with the interval's mean loss parts, the best, the plots
    (celldepth.training.loop.checkpoints.log_point). A fresh run starts a fresh metrics.jsonl."""

    def __init__(self) -> None:
        self.items: list[dict[str, object]] = []
        self.interval = Interval()

    def before_train(self, r: Runner) -> None:
        if r.rank != 0:
            return
        if not r.resume:
            (r.out / "metrics.jsonl").unlink(missing_ok=True)
        cfg = r.cfg
        names = spread(r.val_names, cfg.val_max_scenes)
        self.items = validation_items(r.data.dataset, names, cfg.val_counts, r.spec, cfg.val_seed)

    def after_step(self, r: Runner, step: StepInfo) -> None:
        self.interval.add(step.parts)
        if step.evaluate and r.rank == 0:
            extra = {"stopped_by": step.stopped_by} if step.stopped_by else {}
            log_point(r, self.interval.mean(), self.items, extra)


class CheckpointHook(Hook):
    """``last.pt`` at every evaluation point and ``best.pt`` when it set the best (rank 0);
    runs after :class:`EvalHook`, whose record it stores."""

    def after_step(self, r: Runner, step: StepInfo) -> None:
        if step.evaluate and r.rank == 0:
            save_point(r)


class DistillHook(Hook):
    """The one-pass distillation term ``w_distill · |depth − ensemble(teacher)|``
    (celldepth.training.loop.distill); the frozen teacher is ``cfg.distill_teacher``."""

    def __init__(self) -> None:
        self.teacher: nn.Module | None = None

    def before_train(self, r: Runner) -> None:
        assert r.cfg.distill_teacher, "validate_config requires a teacher with distill_tta"
        self.teacher = load_teacher(r.cfg.distill_teacher, r.device)

    def loss_term(
        self, r: Runner, out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]
    ) -> Term | None:
        assert self.teacher is not None, "before_train loads the teacher"
        term = distill_term(out["depth"], self.teacher, batch, r.cfg.distill_tta)
        return r.cfg.w_distill * term, {"distill_l1": term.item()}


def default_hooks(cfg: TrainConfig) -> list[Hook]:
    """Evaluation, checkpointing and (with ``distill_tta``) distillation, in that order."""
    hooks: list[Hook] = [EvalHook(), CheckpointHook()]
    if cfg.distill_tta != "none" and cfg.distill_teacher:
        hooks.append(DistillHook())
    return hooks
