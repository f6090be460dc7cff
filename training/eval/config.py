"""What one evaluation is: :class:`EvaluateConfig` (celldepth.training.eval.evaluate) and its
command."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from celldepth.core import baselines
from celldepth.training.eval import bootstrap, ledger

BASELINES = tuple(baselines.FILLS)  # evaluate's default methods: every classical fill


@dataclass(frozen=True)
class EvaluateConfig:
    """The ONNX ``model`` scored on the main set ``data`` (and ``data_ood``, (NAME, DIR)
    pairs, in their own tables; ``ablation`` (NAME, MODEL.onnx) pairs on ``data`` only) into
    the report folder ``out``: ``counts`` given contacts, the classical ``methods``, ``seed``
    (input draws and bootstrap), at most ``max_scenes`` per set, ``bootstrap`` resamples, the
    test ``ledger`` (``rescore_reason``: why a model is scored on a set again), folders that
    are no frozen test set only with ``allow_unfrozen``, σ and its coverage with
    ``uncertainty``; with ``card`` the model card too (``train_data``, ``card_notes``,
    ``card_commands`` STEP -> COMMAND). ``threads``: ONNX Runtime intra-op threads."""

    model: Path
    data: Path
    out: Path
    data_ood: list[tuple[str, Path]] = field(default_factory=list)
    ablation: list[tuple[str, Path]] = field(default_factory=list)
    counts: list[int] = field(default_factory=lambda: [50, 150, 300])
    methods: list[str] = field(default_factory=lambda: list(BASELINES))
    seed: int = 0
    max_scenes: int | None = None
    threads: int = 0
    bootstrap: int = bootstrap.RESAMPLES
    ledger: Path = ledger.DEFAULT_LEDGER
    rescore_reason: str | None = None
    allow_unfrozen: bool = False
    uncertainty: bool = True
    quiet: bool = False
    card: bool = False
    train_data: list[Path] = field(default_factory=list)
    card_notes: Path | None = None
    card_commands: dict[str, str] = field(default_factory=dict)


def argv_of(cfg: EvaluateConfig) -> list[str]:
    """The evaluate command line that reproduces the report (recorded in it and the ledger):
    every option that changes what is scored; ``--methods`` when it is not every baseline."""
    argv = ["--model", str(cfg.model), "--data", str(cfg.data)]
    if cfg.data_ood:
        argv += ["--data-ood", *(f"{n}={p}" for n, p in cfg.data_ood)]
    if cfg.ablation:
        argv += ["--ablation", *(f"{n}={p}" for n, p in cfg.ablation)]
    argv += ["--counts", *map(str, cfg.counts), "--seed", str(cfg.seed), "--out", str(cfg.out)]
    if list(cfg.methods) != list(BASELINES):
        argv += ["--methods", *cfg.methods]
    if cfg.max_scenes:
        argv += ["--max-scenes", str(cfg.max_scenes)]
    if not cfg.uncertainty:
        argv += ["--no-uncertainty"]
    if cfg.bootstrap != bootstrap.RESAMPLES:
        argv += ["--bootstrap", str(cfg.bootstrap)]
    if cfg.allow_unfrozen:
        argv += ["--allow-unfrozen"]
    if cfg.rescore_reason:
        argv += ["--rescore-reason", json.dumps(cfg.rescore_reason)]
    return argv
