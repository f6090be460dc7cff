"""The one ONNX Runtime session factory (imported only when a model is loaded).

Every ORT session of the project — the service's, evaluation's, the export's parity check, the
benchmarks' levers and FLOP profiles — is opened by :func:`open_session`, so they all run
the graph with the same options unless a caller asks for another lever by name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from celldepth.core.errors import ModelError
from celldepth.runtime.card import ModelCard, build_card

# Inputs larger than this (pixels) run with arena shrinkage: ORT's CPU arena otherwise keeps the
# peak of the largest request for the life of the process (one 2048×2048 frame: RSS ~950 MB
# afterwards instead of ~330 MB). Typical frames skip it, as shrinking costs time per run.
SHRINK_ABOVE_PIXELS = 1024 * 1024
LEVELS = ("disabled", "basic", "extended", "all")  # graph optimization levels, by name


def shrink_run_options() -> Any:
    """RunOptions that hand the CPU arena's unused memory back after the run."""
    import onnxruntime as ort

    opts = ort.RunOptions()
    opts.add_run_config_entry("memory.enable_memory_arena_shrinkage", "cpu:0")
    return opts


def _level(name: str) -> Any:
    import onnxruntime as ort

    levels = {
        "disabled": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
        "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
        "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
        "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
    }
    if name not in levels:
        raise ValueError(f"level: must be one of {', '.join(LEVELS)}, got {name!r}")
    return levels[name]


def open_session(
    model: str | Path | bytes,
    threads: int = 0,
    *,
    level: str = "all",
    spinning: bool = False,
    profile_prefix: str | Path | None = None,
    optimized_out: str | Path | None = None,
) -> Any:
    """An onnxruntime.InferenceSession on the CPU for a model file (or its serialized bytes).

    ``threads`` intra-op threads (0: ORT's default), one inter-op thread, sequential
    execution, optimization ``level`` (one of LEVELS). ``spinning=False`` (the service's
    setting): no spin-waiting between parallel sections; with ``workers`` requests sharing the
    cores, spinning pool threads burn the CPU the other request needs (celldepth bench, levers:
    2 threads ~170 -> ~100 CPU-ms per 640×480 inference, lower wall time under load).
    ``profile_prefix``: write ORT's profile there (``session.end_profiling()``);
    ``optimized_out``: save the optimized graph there. Raises ModelError naming the model if
    ONNX Runtime cannot load it.
    """
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = _level(level)
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.add_session_config_entry("session.intra_op.allow_spinning", str(int(spinning)))
    if profile_prefix is not None:
        opts.enable_profiling = True
        opts.profile_file_prefix = str(profile_prefix)
    if optimized_out is not None:
        opts.optimized_model_filepath = str(optimized_out)
    source = model if isinstance(model, bytes) else str(model)
    where = "model bytes" if isinstance(model, bytes) else str(model)
    try:
        return ort.InferenceSession(source, opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises several unrelated types for bad files
        raise ModelError(f"{where}: cannot load ONNX model: {exc}") from exc


def load_model(path: Path, threads: int = 0) -> tuple[Any, ModelCard]:
    """Open ``path`` with :func:`open_session`'s defaults and check it is a celldepth model.

    Returns (onnxruntime.InferenceSession, ModelCard); raises ModelError if the file is not a
    usable celldepth model (wrong inputs/outputs, bad metadata, not ONNX at all).
    """
    path = Path(path)
    session = open_session(path, threads)
    meta = session.get_modelmeta().custom_metadata_map
    inputs = [i.name for i in session.get_inputs()]
    outputs = [o.name for o in session.get_outputs()]
    return session, build_card(path, dict(meta), inputs, outputs)
