"""Training configuration: one dataclass, loadable from YAML/JSON and overridable by flags.

Precedence: dataclass defaults < config file (``--config FILE``) < command-line flags. The
flags are derived from the fields (celldepth.training.fields), so a new field needs no hand-written
one.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from celldepth.core import symmetry
from celldepth.training.fields import about, setting

if TYPE_CHECKING:
    from celldepth.core.residual import ResidualCorrection

CONTACT_MODELS = ("point", "tip_max")  # how the loss reads the map at a contact
ARCH_CELLDEPTH, ARCH_UNET = "celldepth", "unet"
ARCHS = (ARCH_CELLDEPTH, ARCH_UNET)  # the networks (celldepth.training.modeling.build)
SCHEDULES = ("cosine", "onecycle", "constant")  # LR schedules (celldepth.training.loop.schedule)
DISTILL_MODES = tuple(symmetry.MODES)  # test-time ensembles a teacher can be run with


@dataclass
class TrainConfig:
    """Everything that defines a training run (all lengths in pixels, heights in µm).

    Model: ``arch`` is ``"celldepth"`` (training/modeling/model.py, the paper's network) or
    ``"unet"`` (training/modeling/unet.py, the plain image-guided U-Net baseline).
    Data: crops of ``crop`` px (a multiple of 32); per sample the contacts are split
    into input (1 - ``heldout_fraction``) / held-out, and the input set is subsampled
    to a uniform random count in [``count_min``, ``count_max``] (capped by availability).
    Loss weights: see training/loop/losses.py. Each field's ``help`` is its
    ``celldepth-train train`` flag's help (celldepth.training.fields).
    """

    # model
    arch: str = setting("celldepth", "network", choices=ARCHS)
    model_width: int = setting(16, "channels per branch at 1/4")
    nspn_iterations: int = setting(6, "NSPN refinement steps")
    refine: bool = setting(True, "NSPN refinement (--no-refine: Table II ablation)")
    use_local: bool = setting(True, "local spread input (--no-local-aug: ablation)")
    use_global: bool = setting(True, "global fill input (--no-global-aug: ablation)")
    # per-image ridge calibration (training/modeling/ridge.py): K image features, 0 = off
    calibration: int = setting(0, "per-image ridge calibration: image features fitted (0: off)")
    calibration_scale: int = setting(4, "resolution of the calibration fit: 1/4 or 1/8")
    # optimisation: the schedule counts optimizer steps (training/loop/schedule.py)
    steps: int | None = setting(
        None, "optimizer steps of the run (the schedule's length; none: epochs × steps/epoch)"
    )
    epochs: int = setting(40, "used only without steps: epochs × steps/epoch")
    batch_size: int = setting(8, "samples per optimizer step")
    lr: float = setting(2e-3, "peak learning rate (AdamW)")
    weight_decay: float = setting(1e-4, "AdamW weight decay")
    schedule: str = setting("cosine", "learning-rate shape over the steps", choices=SCHEDULES)
    warmup_steps: int = setting(100, "linear warmup steps, at most a fifth of the run")
    grad_clip: float = setting(1.0, "gradient norm clip (0: off)")
    seed: int = setting(0, "training seed (weights, sample order, augmentation)")
    eval_every: int | None = setting(
        None, "validate and keep the best every K steps (none: every epoch)"
    )
    # early stop: after this many evaluation points without a better validation MAE (dev
    # held-out contacts of the stored split), the run stops (recorded as "patience"); the rule
    # is part of the config, fixed before the run
    patience: int | None = setting(
        None, "stop after this many evaluations without a better validation MAE (none: off)"
    )
    # safety cap only: a run it stops is cut short by wall time, so NOT reproducible; the
    # run's summary.json and last metrics line record that it triggered
    time_budget_min: float | None = setting(
        None, "safety cap: stop after this wall time (recorded; such a run is not reproducible)"
    )
    # data
    crop: int = setting(256, "training crop side, px (a multiple of 32)")
    samples_per_epoch: int | None = setting(
        None, "samples per epoch (none: one per training scene)"
    )
    count_min: int = setting(30, "fewest input contacts per sample")
    count_max: int = setting(400, "most input contacts per sample")
    heldout_fraction: float = setting(0.3, "share of a sample's contacts held out for the loss")
    # validation scenes come from each dataset's split.json (celldepth.training.data.split_file);
    # val_fraction only splits a folder that has none yet
    val_fraction: float = setting(0.1, "split of a folder without split.json")
    val_counts: list[int] = field(
        default_factory=lambda: [50, 300],
        metadata=about("input contact counts of the validation items"),
    )
    val_max_scenes: int = setting(24, "validation scenes, evenly spaced over the sorted list")
    val_seed: int = setting(0, "held-out contacts of the validation items (apart from seed)")
    num_workers: int = setting(1, "DataLoader worker processes")
    jitter_gain: float = setting(0.15, "multiplicative image gain drawn from 1 ± this")
    jitter_gamma: float = setting(0.2, "image gamma drawn from exp(± this)")
    jitter_noise: float = setting(0.01, "Gaussian noise sigma up to this (image in [0, 1])")
    jitter_invert: float = setting(0.5, "probability of inverting the grey image (polarity)")
    jitter_blur: float = setting(0.0, "Gaussian blur sigma up to this (px), on half the samples")
    # appearance randomization that keeps the geometry (celldepth.training.data.appearance):
    # each is the probability of its transform per sample (0: off)
    jitter_tone: float = setting(0.0, "probability of a random monotone tone curve")
    jitter_relief: float = setting(0.0, "probability of mixing in a directional relief (DIC-like)")
    jitter_bandpass: float = setting(0.0, "probability of a random band-pass / halo filter")
    jitter_illum: float = setting(0.0, "probability of a random illumination field")
    # frame rescale factor drawn log-uniformly from this range before cropping (apparent cell
    # size and contact density per pixel vary with it); [1, 1] = off
    scale_range: list[float] = field(
        default_factory=lambda: [1.0, 1.0],
        metadata=about("frame rescale factor range LO HI, log-uniform ([1, 1]: off)", nargs=2),
    )
    # loss weights
    w_heldout: float = setting(1.0, "loss weight: held-out contacts")
    w_init: float = setting(0.5, "loss weight: the initial (pre-NSPN) map")
    w_aux: float = setting(0.25, "loss weight: the deep-supervision outputs")
    w_input: float = setting(0.1, "loss weight: input contacts")
    w_smooth: float = setting(0.02, "loss weight: edge-aware smoothness")
    w_calib: float = setting(0.25, "loss weight: the per-image ridge map at held-out contacts")
    edge_alpha: float = setting(10.0, "edge-aware smoothness: image-gradient sharpness")
    # σ head (per-pixel Laplace uncertainty, training/modeling/model.py) and its NLL weight
    uncertainty: bool = setting(False, "σ head: per-pixel Laplace scale of the error")
    w_uncertainty: float = setting(0.1, "loss weight: the σ head's Laplace NLL")
    # one-pass distillation of the test-time ensemble (training/loop/distill.py): a term
    # w_distill · |depth − MODE ensemble of the frozen distill_teacher| on the training crops
    distill_tta: str = setting(
        "none",
        "pull the one-pass output towards this ensemble of --distill-teacher",
        choices=DISTILL_MODES,
    )
    distill_teacher: str | None = setting(None, "frozen teacher: checkpoint or exported NAME.pt")
    w_distill: float = setting(0.5, "weight of the distillation term")
    # how a contact reads the map in the loss: "point" (the map at the contact) or "tip_max"
    # (the max over the tip disc, as a real tip touches: celldepth.training.loop.losses module
    # docstring)
    contact_model: str = setting(
        "point",
        "how the loss reads the map at a contact (see celldepth.training.loop.losses)",
        choices=CONTACT_MODELS,
    )
    # overrides of the dataset's own metadata (None: take from dataset.json)
    pixel_size_um: float | None = setting(None, "µm per pixel (none: the dataset's)")
    tip_diameter_um: float | None = setting(None, "tip diameter, µm (none: the dataset's)")
    # logging
    plot_every: int = setting(1, "redraw the plots every K evaluation points (0: never)")
    threads: int | None = setting(None, "torch intra-op threads")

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
    return check_config_keys(data, str(path))


def check_config_keys(values: dict[str, Any], where: str) -> dict[str, Any]:
    """``values``, or ValueError naming ``where`` and the keys that are no TrainConfig field."""
    unknown = sorted(set(values) - config_fields())
    if unknown:
        raise ValueError(f"{where}: unknown config keys {unknown}")
    return values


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
    if cfg.schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, got {cfg.schedule!r}")
    if cfg.arch not in ARCHS:
        raise ValueError(f"arch must be one of {', '.join(ARCHS)}, got {cfg.arch!r}")
    if cfg.uncertainty and cfg.arch != ARCH_CELLDEPTH:
        raise ValueError("uncertainty: the σ head exists for arch celldepth only")
    if cfg.distill_tta not in DISTILL_MODES:
        raise ValueError(
            f"distill_tta must be one of {', '.join(DISTILL_MODES)}, got {cfg.distill_tta!r}"
        )
    if cfg.distill_tta != "none" and not cfg.distill_teacher:
        raise ValueError("distill_teacher: required with distill_tta (a checkpoint or NAME.pt)")
    if cfg.calibration < 0 or cfg.calibration_scale not in (4, 8):
        raise ValueError("calibration must be >= 0 and calibration_scale 4 or 8")
    if cfg.calibration and cfg.arch != ARCH_CELLDEPTH:
        raise ValueError("calibration: the ridge calibration exists for arch celldepth only")
    for key in ("steps", "eval_every", "patience"):
        value = getattr(cfg, key)
        if value is not None and (not isinstance(value, int) or value < 1):
            raise ValueError(f"{key} must be a positive integer or null, got {value!r}")
    if cfg.warmup_steps < 0 or cfg.epochs < 1 or cfg.batch_size < 1:
        raise ValueError("warmup_steps must be >= 0, epochs and batch_size >= 1")


def residual_correction_arg(text: str) -> ResidualCorrection:
    """argparse type of ``--residual-correction JSON`` (export, retag) -> ResidualCorrection."""
    import argparse

    from celldepth.core.residual import from_params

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
