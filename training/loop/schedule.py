"""Step-based schedule: how many optimizer steps a run makes, the learning rate at each, and
the order of the samples, all functions of the config and the step count alone.

A run makes ``steps`` optimizer steps (or ``epochs`` × steps per epoch when ``steps`` is
unset). An epoch is one pass over ``samples_per_epoch`` samples (default: one per training
scene) in an order drawn from ``seed + epoch``; a run stopped mid-epoch resumes at the next
batch of that order (:class:`EpochSampler`), so an interrupted and resumed run makes the
same steps on the same samples as an uninterrupted one. Wall time plays no part:
``time_budget_min`` is only a safety cap that ends a run early (celldepth.training.loop.trainer).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import torch
from torch.utils.data import Sampler

from celldepth.training.config import SCHEDULES, TrainConfig


@dataclass(frozen=True)
class Plan:
    """Step counts of a run: ``total`` steps, ``per_epoch`` steps, ``epochs`` (derived),
    ``warmup`` steps, evaluation every ``eval_every`` steps (and at the last step)."""

    total: int
    per_epoch: int
    epochs: int
    warmup: int
    eval_every: int


def samples_per_rank(samples: int, world: int) -> int:
    """Samples each of ``world`` processes draws per epoch (the order is padded to a multiple
    of ``world`` by repeating its start, as torch's DistributedSampler does)."""
    return math.ceil(samples / world)


def make_plan(cfg: TrainConfig, n_train: int, world: int = 1) -> Plan:
    """The run's :class:`Plan` for ``n_train`` training scenes over ``world`` processes.

    Steps per epoch: samples per rank // batch (a last partial batch is dropped, unless the
    epoch holds less than one batch, then it is one step). Warmup: ``warmup_steps``, at most
    a fifth of the run.
    """
    samples = cfg.samples_per_epoch or n_train
    per_rank = samples_per_rank(samples, world)
    per_epoch = max(per_rank // cfg.batch_size, 1)
    total = int(cfg.steps) if cfg.steps else per_epoch * cfg.epochs
    return Plan(
        total=total,
        per_epoch=per_epoch,
        epochs=math.ceil(total / per_epoch),
        warmup=min(cfg.warmup_steps, total // 5),
        eval_every=int(cfg.eval_every or per_epoch),
    )


def lr_factor(cfg: TrainConfig, step: int, plan: Plan) -> float:
    """LR multiplier for the optimizer step that follows ``step`` steps already taken.

    Linear warmup over ``plan.warmup`` steps ((step + 1) / warmup), then ``cosine`` from 1 to
    0.01 or ``onecycle`` linearly to 0.01 over the remaining steps; ``constant``: 1.
    Raises ValueError for a schedule not in celldepth.training.config.SCHEDULES.
    """
    if cfg.schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, got {cfg.schedule!r}")
    if cfg.schedule == "constant":
        return 1.0
    if step < plan.warmup:
        return (step + 1) / plan.warmup
    q = min((step - plan.warmup) / max(plan.total - plan.warmup - 1, 1), 1.0)
    if cfg.schedule == "onecycle":
        return 0.01 + 0.99 * (1.0 - q)
    return 0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * q))


class EpochSampler(Sampler[int]):
    """Sample indices of one epoch for one process, from batch ``start_batch`` on.

    The order is ``torch.randperm(samples)`` drawn from ``Generator(seed + epoch)``, padded to
    a multiple of ``world`` and strided by ``rank``; then ``start_batch * batch_size`` indices
    are skipped (a resumed run continues mid-epoch without drawing the skipped samples).
    """

    def __init__(
        self,
        samples: int,
        seed: int,
        epoch: int,
        batch_size: int,
        start_batch: int = 0,
        rank: int = 0,
        world: int = 1,
    ) -> None:
        order = torch.randperm(samples, generator=torch.Generator().manual_seed(seed + epoch))
        padded = samples_per_rank(samples, world) * world
        order = torch.cat([order, order[: padded - samples]]) if padded > samples else order
        self.indices = order[rank::world][start_batch * batch_size :].tolist()

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)
