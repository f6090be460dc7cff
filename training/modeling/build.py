"""The one network factory: a model config dict -> the network (CellDepthNet or the U-Net).

The dict is what checkpoints store as ``model_config`` (and the export copies into the ONNX
metadata): ``asdict(ModelConfig)`` for CellDepthNet, ``{"arch": "unet", **asdict(UNetConfig)}``
for the baseline. Training builds from its TrainConfig (:func:`build_for_training`: TrainConfig
-> ModelConfig -> network, the dict only for the checkpoint); export, tuning and benchmarks
rebuild from a checkpoint's dict (:func:`build_from_checkpoint`).
"""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any

from torch import nn

from celldepth.training.config import ARCH_UNET, TrainConfig
from celldepth.training.modeling.model import ModelConfig, build_model
from celldepth.training.modeling.unet import UNetConfig, build_unet


def network_config(cfg: TrainConfig) -> ModelConfig | UNetConfig:
    """The network hyper-parameters of a training run: a ModelConfig (CellDepthNet) or a
    UNetConfig (``arch: unet``).

    Table II's "no local augmentation" (``use_local=False``) is a preprocessing flag: contacts
    enter as single pixels (celldepth.core.preprocess.network_inputs), and the export records it
    in the metadata; CellDepthNet still reads its sparse and weight inputs.
    """
    if cfg.arch == ARCH_UNET:
        return UNetConfig(width=cfg.model_width, use_local=cfg.use_local, use_global=cfg.use_global)
    return ModelConfig(
        width=cfg.model_width,
        nspn_iterations=cfg.nspn_iterations,
        refine=cfg.refine,
        use_global=cfg.use_global,
        uncertainty=cfg.uncertainty,
        calibration=cfg.calibration,
        calibration_scale=cfg.calibration_scale,
    )


def config_dict(net_cfg: ModelConfig | UNetConfig) -> dict[str, Any]:
    """The ``model_config`` dict a checkpoint stores for ``net_cfg`` (module docstring)."""
    if isinstance(net_cfg, UNetConfig):
        return {"arch": ARCH_UNET, **asdict(net_cfg)}
    return asdict(net_cfg)


def model_config_for(cfg: TrainConfig) -> dict[str, Any]:
    """The model_config dict of a training run's network."""
    return config_dict(network_config(cfg))


def build_from_config(
    config: dict[str, Any],
    deform_impl: str = "torch",
    iterations: int | None = None,
    arch: str | None = None,
) -> tuple[nn.Module, dict[str, Any]]:
    """A freshly initialized network for ``config`` and the config it was built with.

    ``arch`` (else ``config["arch"]``, else CellDepthNet) picks the network; for CellDepthNet
    ``deform_impl`` ("torch" | "onnx") and ``iterations`` (NSPN steps to unroll, None: the
    config's) override the config; unknown keys are ignored when building and kept in the
    returned config, which has every ModelConfig field (defaults filled in).
    """
    cfg = dict(config)
    if (arch or cfg.get("arch")) == ARCH_UNET:
        cfg.pop("arch", None)
        ucfg = UNetConfig(**{k: v for k, v in cfg.items() if k in asdict(UNetConfig())})
        return build_unet(ucfg), {"arch": ARCH_UNET, **asdict(ucfg)}
    stored = ModelConfig.from_dict(cfg)
    steps = stored.nspn_iterations if iterations is None else iterations
    mcfg = replace(stored, deform_impl=deform_impl, nspn_iterations=steps)
    return build_model(mcfg), {**asdict(stored), **cfg, "nspn_iterations": steps}


def build_for_training(cfg: TrainConfig) -> tuple[nn.Module, dict[str, Any]]:
    """The network a training run trains (torch deform impl), built from its ModelConfig (or
    UNetConfig) directly, and the model_config dict its checkpoints store."""
    net_cfg = network_config(cfg)
    if isinstance(net_cfg, UNetConfig):
        return build_unet(net_cfg), config_dict(net_cfg)
    return build_model(net_cfg), config_dict(net_cfg)


def build_from_checkpoint(
    ckpt: dict[str, Any], deform_impl: str = "torch", iterations: int | None = None
) -> tuple[nn.Module, dict[str, Any]]:
    """The checkpoint's network with its weights, in eval mode, and its model_config dict."""
    arch = ckpt.get("arch", ckpt["model_config"].get("arch"))
    net, cfg = build_from_config(ckpt["model_config"], deform_impl, iterations, arch)
    net.load_state_dict(ckpt["model"])
    return net.eval(), cfg
