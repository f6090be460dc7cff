"""Weights-only checkpoint ``NAME.pt`` shipped beside ``NAME.onnx``, and reading weights for
``celldepth-train train --init``.

The file is ``torch.save({"state_dict": {name: tensor}, "model_config": {...}})``: tensors,
and a model config of plain JSON values, so ``torch.load(path, weights_only=True)`` reads it
without unpickling code. Its sha256 goes into the ONNX metadata (``weights_sha256``) and the
model card, so the network can be rebuilt (celldepth.training.modeling.build.build_from_config) and
fine-tuned from exactly the shipped weights.
"""

from __future__ import annotations

import hashlib
import io
import json
import pickle
import sys
from pathlib import Path
from typing import Any

import torch
from torch import nn

MAX_BYTES = 5 * 1024 * 1024
# model_config keys that change how a network runs, not its weights
RUNTIME_KEYS = ("deform_impl", "nspn_iterations")


def weights_bytes(state_dict: dict[str, torch.Tensor], model_config: dict[str, Any]) -> bytes:
    """The weights-only file of a network: every tensor detached, contiguous, on the CPU."""
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in state_dict.items()}
    config = json.loads(json.dumps(model_config))  # plain JSON values only
    buf = io.BytesIO()
    torch.save({"state_dict": tensors, "model_config": config}, buf)
    return buf.getvalue()


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def load_weights(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any] | None]:
    """(state_dict, model_config) of a weights-only file or of a full training checkpoint
    (``last.pt``/``best.pt``: key ``model``). Weights-only files load with
    ``weights_only=True``; a training checkpoint (it also holds the optimizer state and the
    history) falls back to a full load, so pass only checkpoints you made."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:  # a training checkpoint holding other objects
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(ckpt, dict):
        raise ValueError(f"--init: {path} is not a checkpoint (got {type(ckpt).__name__})")
    state = ckpt.get("state_dict", ckpt.get("model"))
    if not isinstance(state, dict):
        raise ValueError(f"--init: {path} holds neither 'state_dict' nor 'model' weights")
    return state, ckpt.get("model_config")


def load_into(net: nn.Module, model_config: dict[str, Any], path: str | Path) -> None:
    """Load the weights at ``path`` into ``net`` (built from ``model_config``); ValueError
    naming ``--init`` and the differing model_config keys when the networks do not match."""
    state, stored = load_weights(path)
    if stored is not None:
        differ = sorted(
            k
            for k in set(stored) | set(model_config)
            if k not in RUNTIME_KEYS and stored.get(k) != model_config.get(k)
        )
        if differ:
            pairs = ", ".join(f"{k}: {stored.get(k)!r} vs {model_config.get(k)!r}" for k in differ)
            raise ValueError(f"--init: {path} has another network ({pairs}); match its config")
    net.load_state_dict(state)


def write_weights(path: Path, data: bytes) -> None:
    """Write the weights-only file (from :func:`weights_bytes`); a warning on stderr when it
    is over :data:`MAX_BYTES`, too large to ship in service/models."""
    path.write_bytes(data)
    size = len(data) / 1e6
    print(f"wrote {path} ({size:.2f} MB, sha256 {sha256_hex(data)[:12]}…)")
    if len(data) > MAX_BYTES:
        print(f"warning: {path} is over {MAX_BYTES / 2**20:.0f} MiB", file=sys.stderr)
