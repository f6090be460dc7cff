"""What a simulated dataset is: :class:`SimConfig` and the scene settings it resolves to.

Fields that take several values choose one per scene; ``mixed`` means all. ``modality`` is
the older spelling of ``contrast`` (its ``mixed`` = bright field or phase contrast; used
without ``contrast``). Each field's metadata is its ``celldepth-train simulate`` flag
(celldepth.training.fields); :func:`settings` validates and resolves the choices into the
``generator_settings`` every scene is drawn from (:mod:`celldepth.training.sim.sample`).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from celldepth.training import fields
from celldepth.training.fields import about, required, setting
from celldepth.training.sim import (
    GENERATOR_VERSION,
    camera,
    contact_plans,
    contacts_sim,
    heldout_optics,
)
from celldepth.training.sim.families import FAMILIES
from celldepth.training.sim.optics import CONTRASTS
from celldepth.training.sim.simulate import IMAGE_MODELS

DEFAULT_IMAGE_MODEL = IMAGE_MODELS[0]

CHOICES: dict[str, tuple[str, ...]] = {
    "family": tuple(FAMILIES),
    "contrast": tuple(CONTRASTS),
    "bit_depth": tuple(str(b) for b in camera.BIT_DEPTHS),
    "contact_strategy": contact_plans.CONTACT_STRATEGIES,
    "contact_model": contacts_sim.CONTACT_MODELS,
}


def _many(key: str) -> str:
    return f"{'|'.join(CHOICES[key])}|mixed"


@dataclass(frozen=True)
class SimConfig:
    """A synthetic dataset: ``count`` scenes, scene ``i`` drawn from rng([seed, i])."""

    count: int = required("number of scenes")
    seed: int = required("scene i uses rng([seed, i]); also the split's seed")
    val_fraction: float = setting(
        0.1,
        "validation share of split.json (drawn with --seed; celldepth.training.data.split_file)",
    )
    family: list[str] = field(
        default_factory=lambda: ["hela"], metadata=about(_many("family"), metavar="NAME")
    )
    contrast: list[str] | None = field(
        default=None, metadata=about(_many("contrast"), metavar="NAME")
    )
    modality: str = setting(
        "brightfield",
        "older --contrast; mixed = brightfield|phase (used without --contrast)",
        choices=("brightfield", "phase", "mixed"),
    )
    image_model: str = setting(
        DEFAULT_IMAGE_MODEL,
        "image formation: sim (the renderer) or heldout-optics (the held-out model: test sets "
        "only, never training; contrast brightfield|phase|dic)",
        choices=IMAGE_MODELS,
    )
    bit_depth: list[str] = field(
        default_factory=lambda: ["8"],
        metadata=about("camera output: 8|12|16|mixed", metavar="NAME"),
    )
    defocus_sign: str = setting(
        "mixed",
        "bright field: side of focus (mixed: either, per scene)",
        choices=("mixed", "+", "-"),
    )
    confluence: list[float] = field(
        default_factory=lambda: [0.3, 1.0],
        metadata=about("cell cover drawn per scene from [LO, HI]", nargs=2, metavar=("LO", "HI")),
    )
    pixel_size: list[float] = field(
        default_factory=lambda: [0.293],
        metadata=about(
            "µm per pixel, or LO HI: log-uniform per scene (0.15-0.6: 40x-10x)", metavar="UM"
        ),
    )
    width: int = setting(640, "image width, px")
    height: int = setting(480, "image height, px")
    mitotic_fraction: float = setting(0.04, "share of rounded mitotic cells")
    contacts: int = setting(300, "planned contacts per scene")
    contact_strategy: list[str] = field(
        default_factory=lambda: ["regions"],
        metadata=about(_many("contact_strategy"), metavar="NAME", aliases=("--strategy",)),
    )
    contact_model: list[str] = field(
        default_factory=lambda: ["tip_max"], metadata=about(_many("contact_model"), metavar="NAME")
    )
    tip_diameter: float = setting(0.5, "pipette tip, µm")
    z_step: float = setting(0.1, "contact z step, µm")


def _names(
    flag: str, key: str, values: list[str], valid: tuple[str, ...] | None = None
) -> list[str]:
    """Validated choice list: ``mixed`` expands to all ``valid`` (default ``CHOICES[key]``);
    ValueError naming the flag if unknown."""
    valid = CHOICES[key] if valid is None else valid
    if "mixed" in values:
        return list(valid)
    bad = [v for v in values if v not in valid]
    if bad:
        raise ValueError(f"{flag}: unknown {bad}; valid: {', '.join(valid)}, mixed")
    return list(dict.fromkeys(values))


def check(cfg: SimConfig) -> None:
    """ValueError naming the flag of an out-of-range value."""
    lo, hi = sorted(cfg.confluence)
    if not (lo >= 0.05 and hi <= 1.2):
        raise ValueError(f"--confluence: values must be in [0.05, 1.2], got {lo} {hi}")
    if cfg.count < 1 or cfg.contacts < 3:
        raise ValueError("--count must be >= 1, --contacts >= 3")
    px = sorted(cfg.pixel_size)
    if len(px) > 2 or px[0] <= 0:
        raise ValueError(f"--pixel-size: one value or LO HI, all > 0, got {cfg.pixel_size}")
    if not 0.0 <= cfg.val_fraction < 1.0:
        raise ValueError(f"--val-fraction: must be in [0, 1), got {cfg.val_fraction}")
    if cfg.image_model not in IMAGE_MODELS:
        raise ValueError(f"--image-model: one of {', '.join(IMAGE_MODELS)}, got {cfg.image_model}")


def _contrasts(cfg: SimConfig) -> list[str]:
    """The contrast list of ``cfg``, validated against its image model's modes."""
    legacy = ["brightfield", "phase"] if cfg.modality == "mixed" else [cfg.modality]
    valid = None if cfg.image_model == DEFAULT_IMAGE_MODEL else heldout_optics.MODES
    return _names("--contrast", "contrast", cfg.contrast or legacy, valid)


def settings(cfg: SimConfig) -> dict[str, Any]:
    """The ``generator_settings`` of ``cfg`` (choices resolved); ValueError naming the flag."""
    check(cfg)
    contrast = _contrasts(cfg)
    px = sorted(cfg.pixel_size)
    model = {} if cfg.image_model == DEFAULT_IMAGE_MODEL else {"image_model": cfg.image_model}
    return {
        "seed": cfg.seed,
        "count": cfg.count,
        "contacts": cfg.contacts,
        "family": _names("--family", "family", cfg.family),
        "contrast": contrast,
        "modality": contrast[0] if len(contrast) == 1 else "mixed",
        "contact_strategy": _names("--contact-strategy", "contact_strategy", cfg.contact_strategy),
        "contact_model": _names("--contact-model", "contact_model", cfg.contact_model),
        "bit_depth": [int(b) for b in _names("--bit-depth", "bit_depth", cfg.bit_depth)],
        "defocus_sign": cfg.defocus_sign,
        "confluence": sorted(cfg.confluence),
        "pixel_size": [px[0], px[-1]],
        "width": cfg.width,
        "height": cfg.height,
        "tip_diameter": cfg.tip_diameter,
        "z_step": cfg.z_step,
        "mitotic_fraction": cfg.mitotic_fraction,
        **model,
    }


def image_model(resolved: dict[str, Any]) -> str:
    """The image model of resolved settings (:func:`settings`; absent: the default)."""
    return str(resolved.get("image_model", DEFAULT_IMAGE_MODEL))


def generator_version(model: str = DEFAULT_IMAGE_MODEL, base: str = GENERATOR_VERSION) -> str:
    """The generator string a data set of image model ``model`` records: the simulator's
    version ``base``, joined by the held-out model's (``celldepth-sim 2 + heldout-optics 1``)."""
    if model == DEFAULT_IMAGE_MODEL:
        return base
    if model != heldout_optics.IMAGE_MODEL:
        raise ValueError(f"--image-model: one of {', '.join(IMAGE_MODELS)}, got {model}")
    return f"{base} + {heldout_optics.VERSION}"


def config_record(cfg: SimConfig) -> dict[str, Any]:
    """``cfg`` as the JSON dict dataset.json keeps (``image_model`` only when not the default)."""
    record = fields.as_dict(cfg)
    if cfg.image_model == DEFAULT_IMAGE_MODEL:
        del record["image_model"]
    return record


def image_model_meta(resolved: dict[str, Any]) -> dict[str, Any]:
    """dataset.json's extra keys for the held-out model (its ranges); none for the default."""
    if image_model(resolved) == DEFAULT_IMAGE_MODEL:
        return {}
    return {"image_model": image_model(resolved), "image_model_ranges": heldout_optics.ranges()}


def from_values(values: dict[str, Any]) -> SimConfig:
    """A SimConfig from plain (YAML / JSON) values, converted as the flags convert them."""
    return SimConfig(**fields.coerce(SimConfig, values, "simulate"))


def command_line(cfg: SimConfig, out: Path) -> str:
    """The ``celldepth-train simulate`` command that writes ``cfg`` into ``out``."""
    head = ["--out", str(out), "--count", str(cfg.count), "--seed", str(cfg.seed)]
    rest = fields.config_argv(cfg, skip=("count", "seed"))
    return shlex.join(["celldepth-train", "simulate", *head, *rest])
