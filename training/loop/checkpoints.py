"""Evaluation points of a run (rank 0, every ``eval_every`` steps and at the last step):
validation, a metrics.jsonl line and the plots (:func:`log_point`,
celldepth.training.loop.hooks.EvalHook),
``last.pt`` / ``best.pt`` (:func:`save_point`, celldepth.training.loop.hooks.CheckpointHook).

Validation = held-out-contact MAE (µm) on full frames of the validation scenes of each
dataset's stored split (contacts only), per input count, for the network and for the Delaunay
fill it starts from; ``val_mae`` (the mean over counts) selects ``best.pt``. The items are
fixed by ``val_seed``, so every run and stage on the same data scores the same items.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from celldepth.training.config import TrainConfig
from celldepth.training.eval import plots


class RunState(Protocol):
    """What an evaluation point reads of a run (celldepth.training.loop.runner.Runner); it sets
    ``best`` and ``best_step``."""

    best: float
    best_step: int

    @property
    def model(self) -> nn.Module: ...
    @property
    def model_config(self) -> dict[str, Any]: ...
    @property
    def cfg(self) -> TrainConfig: ...
    @property
    def opt(self) -> torch.optim.Optimizer: ...
    @property
    def out(self) -> Path: ...
    @property
    def device(self) -> torch.device: ...
    @property
    def epoch(self) -> int: ...
    @property
    def batch_in_epoch(self) -> int: ...
    @property
    def step(self) -> int: ...
    @property
    def elapsed(self) -> float: ...
    @property
    def history(self) -> list[dict[str, Any]]: ...
    @property
    def val_names(self) -> list[str]: ...
    @property
    def data_records(self) -> list[dict[str, Any]]: ...


@torch.no_grad()
def validate(model: nn.Module, items: list[dict[str, Any]], device: torch.device) -> dict[str, Any]:
    """Held-out-contact MAE (µm) per count for the network and for the Delaunay fill input."""
    from celldepth.core import preprocess
    from celldepth.training.loop.losses import sample_at

    model.eval()
    net: dict[str, list[float]] = {}
    fill: dict[str, list[float]] = {}
    examples: list[tuple[np.ndarray, np.ndarray, np.ndarray, str]] = []
    for it in items:
        x = {
            k: torch.from_numpy(np.asarray(it["inputs"][k], np.float32)).to(device)
            for k in ("image", "sparse", "weight", "fill")
        }
        depth = model(x["image"], x["sparse"], x["weight"], x["fill"])["depth"]
        pred = preprocess.crop(depth.cpu().numpy(), it["shape"]).reshape(it["shape"])
        base = preprocess.crop(it["inputs"]["fill"], it["shape"]).reshape(it["shape"])
        held = torch.from_numpy(it["held_points"].astype(np.float32))[None]
        for store, arr in ((net, pred), (fill, base)):
            vals = sample_at(torch.from_numpy(np.ascontiguousarray(arr))[None, None], held)
            err = (vals - held[..., 2]).abs().mean().item() if held.shape[1] else 0.0
            store.setdefault(str(it["count"]), []).append(err)
        if len(examples) < 2 and it["count"] == max(i["count"] for i in items):
            img = preprocess.crop(it["inputs"]["image"], it["shape"]).reshape(it["shape"])
            examples.append((img, pred, it["input_points"], it["name"]))
    val = {c: float(np.mean(v)) for c, v in net.items()}
    return {
        "val": val,
        "val_delaunay": {c: float(np.mean(v)) for c, v in fill.items()},
        "val_mae": float(np.mean(list(val.values()))),
        "examples": examples,
    }


def save_checkpoint(r: RunState, path: Path, record: dict[str, Any]) -> None:
    """Checkpoint in the interface format (model, model_config, train_config, step, metrics,
    training_data…); ``epoch`` / ``batch_in_epoch`` say where a resumed run continues."""
    tmp = path.with_suffix(".tmp")
    torch.save(
        {
            "model": r.model.state_dict(),
            "model_config": r.model_config,
            "train_config": r.cfg.to_dict(),
            "arch": r.cfg.arch,
            "epoch": r.epoch,
            "batch_in_epoch": r.batch_in_epoch,
            "step": r.step,
            "elapsed_s": r.elapsed,
            "best": r.best,
            "best_step": r.best_step,
            "metrics": record,
            "history": r.history,
            "optimizer": r.opt.state_dict(),
            "rng": {"torch": torch.get_rng_state()},
            "val_names": r.val_names,
            "training_data": r.data_records,
        },
        tmp,
    )
    tmp.replace(path)


def log_point(
    r: RunState,
    train_parts: dict[str, float],
    val_items: list[dict[str, Any]],
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Rank 0: validate, append the record to the history and metrics.jsonl, keep the best
    (``best`` / ``best_step``), draw the plots; returns the record. ``extra`` (e.g.
    ``stopped_by``) is added to the record."""
    res: dict[str, Any] = {"val": {}, "val_delaunay": {}, "examples": []}
    res["val_mae"] = train_parts.get("heldout_l1", math.inf)
    if val_items:
        res = validate(r.model, val_items, r.device)
    record = {
        "step": r.step,
        "epoch": r.epoch,
        "elapsed_s": round(r.elapsed, 1),
        "lr": r.opt.param_groups[0]["lr"],
        "train": train_parts,
        "val": res["val"],
        "val_delaunay": res["val_delaunay"],
        "val_mae": res["val_mae"],
        **(extra or {}),
    }
    r.history.append(record)
    with open(r.out / "metrics.jsonl", "a") as fh:
        fh.write(json.dumps(record) + "\n")
    improved = res["val_mae"] < r.best
    if improved:
        r.best, r.best_step = res["val_mae"], r.step
    if r.cfg.plot_every and len(r.history) % r.cfg.plot_every == 0:
        plots.plot_curves(r.history, r.out / "curves.png")
        plots.plot_examples(res["examples"], r.out / "examples.png")
    tqdm.write(
        f"step {r.step} epoch {r.epoch} {r.elapsed / 60:.1f} min "
        f"train {train_parts.get('heldout_l1', math.nan):.4f} val {res['val']} "
        f"delaunay {res['val_delaunay']}{' *' if improved else ''}"
    )
    return record


def save_point(r: RunState) -> None:
    """Rank 0: ``last.pt`` with the latest record, and ``best.pt`` when that record set the
    best (``best_step`` is this step)."""
    record = r.history[-1] if r.history else {}
    save_checkpoint(r, r.out / "last.pt", record)
    if r.best_step == r.step:
        save_checkpoint(r, r.out / "best.pt", record)
