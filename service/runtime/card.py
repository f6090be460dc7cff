"""Model card: what the bundled (or ``--model``) ONNX file says about itself.

The exporter stores ``metadata_props`` as JSON strings (name, version, pixel_size_um,
tip_diameter_um, pad_multiple, normalization, nspn_iterations, training_config, metrics and,
for models shipped with them, postprocess: the contact-consistency correction's parameters, and
tta: the test-time symmetry ensemble, celldepth.core.symmetry). A
sibling ``NAME.json`` model card, when present, adds fields the ONNX file lacks.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from celldepth.core import residual, symmetry
from celldepth.core.dataset import DEFAULT_PIXEL_SIZE_UM, DEFAULT_TIP_DIAMETER_UM
from celldepth.core.errors import ModelError
from celldepth.core.hashing import sha256_file

REQUIRED_INPUTS = ("image", "sparse", "weight", "fill")
REQUIRED_OUTPUT = "depth"
DEFAULT_PAD_MULTIPLE = 32


@dataclass
class ModelCard:
    """Identity and preprocessing parameters of one ONNX model."""

    name: str
    version: str
    sha256: str
    path: str
    pixel_size_um: float = DEFAULT_PIXEL_SIZE_UM
    tip_diameter_um: float = DEFAULT_TIP_DIAMETER_UM
    pad_multiple: int = DEFAULT_PAD_MULTIPLE
    use_local: bool = True
    use_global: bool = True
    residual: residual.ResidualCorrection | None = None  # contact-consistency post-step
    tta: str = "none"  # test-time symmetry ensemble (celldepth.core.symmetry.MODES)
    inputs: list[str] = field(default_factory=lambda: list(REQUIRED_INPUTS))
    outputs: list[str] = field(default_factory=lambda: [REQUIRED_OUTPUT])
    metrics: dict[str, Any] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def decode_metadata(raw_meta: dict[str, str]) -> dict[str, Any]:
    """ONNX metadata_props with each JSON value decoded (strings that are not JSON kept)."""
    return {k: _loads(v) for k, v in raw_meta.items()}


def _loads(value: str) -> Any:
    try:
        return json.loads(value)
    except (ValueError, TypeError):
        return value


def model_flag(meta: dict[str, Any], key: str) -> bool:
    """Look for a boolean model option at top level, in model_config or in training_config."""
    cfg = meta.get("training_config")
    nested = cfg.get("model") if isinstance(cfg, dict) else None
    for source in (meta, meta.get("model_config"), cfg, nested):
        if isinstance(source, dict) and isinstance(source.get(key), bool):
            return bool(source[key])
    return True


def _positive(meta: dict[str, Any], key: str, default: float) -> float:
    value = meta.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ModelError(f"model metadata {key!r} must be a positive number, got {value!r}")
    return float(value)


def build_card(
    path: Path, raw_meta: dict[str, str], inputs: list[str], outputs: list[str]
) -> ModelCard:
    """Check an ONNX model's interface and metadata; raise ModelError naming what is wrong."""
    missing = [n for n in REQUIRED_INPUTS if n not in inputs]
    if missing:
        raise ModelError(f"{path}: model inputs {inputs} lack {missing}")
    if REQUIRED_OUTPUT not in outputs:
        raise ModelError(f"{path}: model outputs {outputs} lack {REQUIRED_OUTPUT!r}")
    meta = decode_metadata(raw_meta)
    sidecar = path.with_suffix(".json")
    if sidecar.is_file():
        extra = json.loads(sidecar.read_text())
        if isinstance(extra, dict):
            meta = {**extra, **meta}
    pad = _positive(meta, "pad_multiple", DEFAULT_PAD_MULTIPLE)
    if pad != int(pad):
        raise ModelError(f"model metadata 'pad_multiple' must be an integer, got {pad}")
    metrics = meta.get("metrics")
    try:
        post = residual.from_metadata(meta)
    except (ValueError, TypeError) as exc:
        raise ModelError(f"{path}: model metadata 'postprocess': {exc}") from None
    try:
        tta = symmetry.from_metadata(meta)
    except ValueError as exc:
        raise ModelError(f"{path}: {exc}") from None
    return ModelCard(
        name=str(meta.get("name", path.stem)),
        version=str(meta.get("version", "0")),
        sha256=sha256_file(path),
        path=str(path),
        pixel_size_um=_positive(meta, "pixel_size_um", DEFAULT_PIXEL_SIZE_UM),
        tip_diameter_um=_positive(meta, "tip_diameter_um", DEFAULT_TIP_DIAMETER_UM),
        pad_multiple=int(pad),
        use_local=model_flag(meta, "use_local"),
        use_global=model_flag(meta, "use_global"),
        residual=post,
        tta=tta,
        inputs=list(inputs),
        outputs=list(outputs),
        metrics=metrics if isinstance(metrics, dict) else {},
        metadata={k: v for k, v in meta.items() if k != "metrics"},
    )
