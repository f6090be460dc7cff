"""The one ONNX Runtime session of a service process (imported only when a model is loaded)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from service.runtime.card import ModelCard, ModelError, build_card

# Inputs larger than this (pixels) run with arena shrinkage: ORT's CPU arena otherwise keeps the
# peak of the largest request for the life of the process (one 2048×2048 frame: RSS ~950 MB
# afterwards instead of ~330 MB). Typical frames skip it, as shrinking costs time per run.
SHRINK_ABOVE_PIXELS = 1024 * 1024


def shrink_run_options() -> Any:
    """RunOptions that hand the CPU arena's unused memory back after the run."""
    import onnxruntime as ort

    opts = ort.RunOptions()
    opts.add_run_config_entry("memory.enable_memory_arena_shrinkage", "cpu:0")
    return opts


def open_session(path: Path, threads: int) -> tuple[Any, ModelCard]:
    """Open ``path`` on the CPU with ``threads`` intra-op threads (not spinning) and all graph
    optimizations.

    Returns (onnxruntime.InferenceSession, ModelCard); raises ModelError if the file is not a
    usable celldepth model (wrong inputs/outputs, bad metadata, not ONNX at all).
    """
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    # No spin-waiting between parallel sections: with ``workers`` requests sharing the cores,
    # spinning pool threads burn the CPU the other request needs (celldepth bench, levers:
    # 2 threads ~170 -> ~100 CPU-ms per 640×480 inference, lower wall time under load).
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises several unrelated types for bad files
        raise ModelError(f"{path}: cannot load ONNX model: {exc}") from exc
    meta = session.get_modelmeta().custom_metadata_map
    inputs = [i.name for i in session.get_inputs()]
    outputs = [o.name for o in session.get_outputs()]
    return session, build_card(path, dict(meta), inputs, outputs)
