"""Training configuration: one dataclass, loadable from YAML/JSON and overridable by flags.

Precedence: dataclass defaults < config file (``--config FILE``) < command-line flags.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

CONTACT_MODELS = ("point", "tip_max")  # how the loss reads the map at a contact


@dataclass
class TrainConfig:
    """Everything that defines a training run (all lengths in pixels, heights in µm).

    Model: ``arch`` is ``"celldepth"`` (training/modeling/model.py, the paper's network) or
    ``"unet"`` (training/modeling/unet.py, the plain image-guided U-Net baseline).
    Data: crops of ``crop`` px (a multiple of 32); per sample the contacts are split
    into input (1 - ``heldout_fraction``) / held-out, and the input set is subsampled
    to a uniform random count in [``count_min``, ``count_max``] (capped by availability).
    Loss weights: see training/loop/losses.py.
    """

    # model
    arch: str = "celldepth"
    model_width: int = 16
    nspn_iterations: int = 6
    refine: bool = True
    use_local: bool = True
    use_global: bool = True
    # optimisation: the schedule counts optimizer steps (training/loop/schedule.py)
    steps: int | None = None  # None: epochs × steps per epoch
    epochs: int = 40  # used only when steps is None
    batch_size: int = 8
    lr: float = 2e-3
    weight_decay: float = 1e-4
    schedule: str = "cosine"  # "cosine" | "onecycle" | "constant", over steps
    warmup_steps: int = 100  # linear warmup, at most a fifth of the run
    grad_clip: float = 1.0
    seed: int = 0
    eval_every: int | None = None  # validate / keep best every K steps (None: every epoch)
    # safety cap only: a run it stops is cut short by wall time, so NOT reproducible; the
    # run's summary.json and last metrics line record that it triggered
    time_budget_min: float | None = None
    # data
    crop: int = 256
    samples_per_epoch: int | None = None  # None: one sample per training scene
    count_min: int = 30
    count_max: int = 400
    heldout_fraction: float = 0.3
    # validation scenes come from each dataset's split.json (training.data.split_file);
    # val_fraction only splits a folder that has none yet
    val_fraction: float = 0.1
    val_counts: list[int] = field(default_factory=lambda: [50, 300])
    val_max_scenes: int = 24  # at most this many, evenly spaced over the sorted list
    val_seed: int = 0  # held-out contacts of the validation items (apart from seed)
    num_workers: int = 1
    jitter_gain: float = 0.15  # multiplicative gain drawn from 1 ± this
    jitter_gamma: float = 0.2  # gamma drawn from exp(± this)
    jitter_noise: float = 0.01  # Gaussian noise sigma up to this (image in [0, 1])
    jitter_invert: float = 0.5  # probability of inverting the grey image (contrast polarity)
    jitter_blur: float = 0.0  # Gaussian blur sigma up to this (px), on half of the samples
    # frame rescale factor drawn log-uniformly from this range before cropping (apparent cell
    # size and contact density per pixel vary with it); [1, 1] = off
    scale_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    # loss weights
    w_heldout: float = 1.0
    w_init: float = 0.5
    w_aux: float = 0.25
    w_input: float = 0.1
    w_smooth: float = 0.02
    edge_alpha: float = 10.0
    # σ head (per-pixel Laplace uncertainty, training/modeling/model.py) and its NLL weight
    uncertainty: bool = False
    w_uncertainty: float = 0.1
    # one-pass distillation of the test-time ensemble (training/loop/distill.py): a term
    # w_distill · |depth − MODE ensemble of the frozen distill_teacher| on the training crops
    distill_tta: str = "none"  # none | hflip | flip4 | d4
    distill_teacher: str | None = None  # checkpoint or exported NAME.pt
    w_distill: float = 0.5
    # how a contact reads the map in the loss: "point" (the map at the contact) or "tip_max"
    # (the max over the tip disc, as a real tip touches: training.loop.losses module docstring)
    contact_model: str = "point"
    # overrides of the dataset's own metadata (None: take from dataset.json)
    pixel_size_um: float | None = None
    tip_diameter_um: float | None = None
    # logging
    plot_every: int = 1
    threads: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def config_fields() -> set[str]:
    """Names of every TrainConfig field."""
    return {f.name for f in fields(TrainConfig)}


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML (``.yaml``/``.yml``) or JSON config file into a dict of TrainConfig fields.

    Raises ValueError naming unknown keys, so a typo does not silently do nothing.
    """
    path = Path(path)
    text = path.read_text()
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        data = yaml.safe_load(text) or {}
    else:
        data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of config keys, got {type(data).__name__}")
    unknown = sorted(set(data) - config_fields())
    if unknown:
        raise ValueError(f"{path}: unknown config keys {unknown}")
    return data


def build_config(file_values: dict[str, Any], overrides: dict[str, Any]) -> TrainConfig:
    """Defaults, then ``file_values``, then non-None ``overrides`` (flags)."""
    merged: dict[str, Any] = dict(file_values)
    merged.update({k: v for k, v in overrides.items() if v is not None and k in config_fields()})
    cfg = TrainConfig(**merged)
    validate_config(cfg)
    return cfg


def validate_config(cfg: TrainConfig) -> None:
    """Raise ValueError for inconsistent settings."""
    if cfg.crop % 32:
        raise ValueError(f"crop must be a multiple of 32, got {cfg.crop}")
    if cfg.contact_model not in CONTACT_MODELS:
        raise ValueError(f"contact_model must be 'point' or 'tip_max', got {cfg.contact_model!r}")
    if not 0.0 < cfg.heldout_fraction < 1.0:
        raise ValueError(f"heldout_fraction must be in (0, 1), got {cfg.heldout_fraction}")
    if not 3 <= cfg.count_min <= cfg.count_max:
        raise ValueError(f"need 3 <= count_min <= count_max, got {cfg.count_min}, {cfg.count_max}")
    if len(cfg.scale_range) != 2 or not 0.0 < cfg.scale_range[0] <= cfg.scale_range[1]:
        raise ValueError(f"scale_range must be [lo, hi] with 0 < lo <= hi, got {cfg.scale_range}")
    if cfg.schedule not in ("cosine", "onecycle", "constant"):
        raise ValueError(f"schedule must be cosine, onecycle or constant, got {cfg.schedule!r}")
    if cfg.arch not in ("celldepth", "unet"):
        raise ValueError(f"arch must be celldepth or unet, got {cfg.arch!r}")
    if cfg.uncertainty and cfg.arch != "celldepth":
        raise ValueError("uncertainty: the σ head exists for arch celldepth only")
    if cfg.distill_tta not in ("none", "hflip", "flip4", "d4"):
        raise ValueError(f"distill_tta must be none, hflip, flip4 or d4, got {cfg.distill_tta!r}")
    if cfg.distill_tta != "none" and not cfg.distill_teacher:
        raise ValueError("distill_teacher: required with distill_tta (a checkpoint or NAME.pt)")
    for key in ("steps", "eval_every"):
        value = getattr(cfg, key)
        if value is not None and (not isinstance(value, int) or value < 1):
            raise ValueError(f"{key} must be a positive integer or null, got {value!r}")
    if cfg.warmup_steps < 0 or cfg.epochs < 1 or cfg.batch_size < 1:
        raise ValueError("warmup_steps must be >= 0, epochs and batch_size >= 1")


def residual_correction_arg(text: str) -> Any:
    """argparse type of ``--residual-correction JSON`` (export, retag) -> ResidualCorrection."""
    import argparse

    from service.core.residual import from_params

    try:
        return from_params(json.loads(text))
    except (ValueError, TypeError) as exc:
        raise argparse.ArgumentTypeError(f"--residual-correction: {exc}") from None


def name_value_pairs(items: list[str], flag: str) -> list[tuple[str, str]]:
    """``NAME=VALUE`` command-line items -> [(NAME, VALUE)]; SystemExit naming ``flag`` if bad."""
    pairs = []
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise SystemExit(f"{flag}: expected NAME=VALUE, got {item!r}")
        pairs.append((name, value))
    return pairs
