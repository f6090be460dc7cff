"""The metadata of an exported model: ``metadata_props`` (every value a JSON string) and the
names of the graph's inputs and outputs (celldepth.training.export.onnx module docstring)."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Any

import onnx
import onnxruntime as ort
import torch

from celldepth.core import preprocess, symmetry
from celldepth.core.residual import ResidualCorrection

INPUT_NAMES = list(preprocess.INPUT_NAMES)
OUTPUT_NAME = "depth"
UNCERTAINTY_NAME = "uncertainty"  # second output of a model with a σ head


def metadata(
    ckpt: dict[str, Any],
    model_cfg: dict[str, Any],
    name: str,
    version: str,
    opset: int,
    post: ResidualCorrection | None = None,
    tta: str = "none",
) -> dict[str, str]:
    """metadata_props: every value a JSON string. ``post``: the contact-consistency
    correction the engine applies after the network (celldepth.core.residual), if any;
    ``tta``: the test-time symmetry ensemble it runs with (celldepth.core.symmetry)."""
    train_cfg = ckpt.get("train_config", {}) or {}
    normalization = {
        "function": "celldepth.core.preprocess.normalize_image",
        "version": preprocess.NORMALIZATION,
        "description": preprocess.NORMALIZATION,
    }
    props: dict[str, Any] = {
        "name": name,
        "version": version,
        "model_config": model_cfg,
        "training_config": train_cfg,
        "pixel_size_um": train_cfg.get("pixel_size_um", 0.293),
        "tip_diameter_um": train_cfg.get("tip_diameter_um", 0.5),
        "pad_multiple": preprocess.PAD_MULTIPLE,
        "normalization": normalization,
        "nspn_iterations": model_cfg.get("nspn_iterations", 0),
        # how the engine must build the inputs (Table II ablations turn these off)
        "use_local": bool(train_cfg.get("use_local", True)),
        "use_global": bool(train_cfg.get("use_global", True)),
        "metrics": ckpt.get("metrics", {}),
        "epoch": ckpt.get("epoch"),
        "step": ckpt.get("step"),
        # per training folder: content and split hashes (celldepth.training.data.run_data)
        "training_data": ckpt.get("training_data", []),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "torch_version": torch.__version__,
        "onnxruntime_version": ort.__version__,
        "opset": opset,
        "inputs": INPUT_NAMES,
        "output": OUTPUT_NAME,
    }
    if model_cfg.get("uncertainty"):
        props["outputs"] = [OUTPUT_NAME, UNCERTAINTY_NAME]
    if post is not None:
        props["postprocess"] = {"residual_correction": post.to_json()}
    props["tta"] = symmetry.check_mode(tta)
    return {k: json.dumps(v, default=str) for k, v in props.items()}


def attach_metadata(model_bytes: bytes, props: dict[str, str]) -> onnx.ModelProto:
    """Parse, set metadata_props and doc string, run the checker."""
    model = onnx.load_from_string(model_bytes)
    del model.metadata_props[:]
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.doc_string = "celldepth: image + sparse contacts -> dense height (µm)"
    model.producer_name = "celldepth-train export"
    onnx.checker.check_model(model, full_check=True)
    return model
