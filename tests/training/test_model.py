"""CellDepthNet: output shapes, non-negativity, fill fallback, ablation switches, gradients."""

from __future__ import annotations

from dataclasses import asdict

import pytest
import torch

from celldepth.training.modeling.model import ModelConfig, build_model

torch.set_num_threads(1)


def _inputs(b: int, h: int, w: int, seed: int = 0) -> list[torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    image = torch.randn(b, 1, h, w, generator=gen)
    fill = 3.0 * torch.rand(b, 1, h, w, generator=gen)
    weight = (torch.rand(b, 1, h, w, generator=gen) > 0.97).float()
    sparse = weight * 4.0 * torch.rand(b, 1, h, w, generator=gen)
    return [image, sparse, weight, fill]


@pytest.mark.parametrize("hw", [(32, 32), (64, 96), (96, 64)])
@pytest.mark.parametrize("scale", [2, 4])
def test_forward_shapes(hw: tuple[int, int], scale: int) -> None:
    h, w = hw
    model = build_model(ModelConfig(width=8, nspn_scale=scale)).eval()
    with torch.no_grad():
        out = model(*_inputs(2, h, w))
    assert out["depth"].shape == (2, 1, h, w)
    assert out["init"].shape == (2, 1, h, w)
    assert len(out["aux"]) == 2
    assert all(a.shape == (2, 1, h, w) for a in out["aux"])
    assert float(out["depth"].min()) >= 0.0


def test_untrained_model_returns_fill_where_no_contacts() -> None:
    """Residual heads start at zero: init == fill exactly (fill is ≥ 0 here)."""
    model = build_model(ModelConfig(width=8, refine=False)).eval()
    inputs = _inputs(1, 64, 64)
    with torch.no_grad():
        out = model(*inputs)
    torch.testing.assert_close(out["init"], inputs[3])
    torch.testing.assert_close(out["depth"], inputs[3])


def test_refined_output_keeps_contacts() -> None:
    model = build_model(ModelConfig(width=8, nspn_scale=2)).eval()
    image, sparse, weight, fill = _inputs(1, 64, 64, seed=3)
    with torch.no_grad():
        depth = model(image, sparse, weight, fill)["depth"]
    pinned = weight > 0.5
    torch.testing.assert_close(depth[pinned], sparse[pinned])


def test_no_global_means_residual_only() -> None:
    model = build_model(ModelConfig(width=8, use_global=False, refine=False)).eval()
    image, sparse, weight, fill = _inputs(1, 32, 32)
    with torch.no_grad():
        out = model(image, sparse, weight, fill)["init"]
    assert float(out.abs().max()) == 0.0  # zero heads, no fill: residual alone is zero


def test_no_local_ablation_is_preprocessing_and_the_net_still_reads_contacts() -> None:
    """Table II's no-local run feeds single-pixel contacts; its network keeps its sparse input."""
    from celldepth.training.config import TrainConfig
    from celldepth.training.modeling.build import build_for_training

    torch.manual_seed(0)
    model, mcfg = build_for_training(TrainConfig(model_width=8, use_local=False))
    assert "use_local" not in mcfg
    assert ModelConfig.from_dict({**mcfg, "use_local": False}) == ModelConfig.from_dict(mcfg)
    image, sparse, weight, fill = _inputs(1, 32, 32)
    with torch.no_grad():
        a = model.eval()(image, sparse, weight, fill)["depth"]
        b = model(image, torch.zeros_like(sparse), torch.zeros_like(weight), fill)["depth"]
    assert float((a - b).abs().max()) > 1e-3


def test_backward_reaches_every_parameter_group() -> None:
    model = build_model(ModelConfig(width=8)).train()
    out = model(*_inputs(2, 64, 64))
    loss = out["depth"].mean() + out["init"].mean() + sum(a.mean() for a in out["aux"])
    loss.backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert not missing
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    head = dict(model.named_parameters())["decoder.heads.2.weight"]
    assert head.grad is not None and float(head.grad.abs().sum()) > 0


def test_negative_prediction_still_gets_gradient() -> None:
    """The clamp at the end is straight-through in training: the gradient does not die."""
    model = build_model(ModelConfig(width=8, refine=False)).train()
    image, sparse, weight, _ = _inputs(1, 32, 32)
    fill = torch.full((1, 1, 32, 32), -1.0)
    out = model(image, sparse, weight, fill)["init"]
    assert float(out.detach().max()) == 0.0
    out.sum().backward()
    grad = dict(model.named_parameters())["decoder.heads.2.bias"].grad
    assert grad is not None and float(grad.abs().sum()) > 0


def test_config_roundtrip_ignores_unknown_keys() -> None:
    cfg = ModelConfig(width=16, nspn_iterations=3)
    data = asdict(cfg) | {"future_option": 1}
    assert ModelConfig.from_dict(data) == cfg


def test_bad_config_rejected() -> None:
    with pytest.raises(ValueError, match="deform_impl"):
        build_model(ModelConfig(deform_impl="cuda"))
    with pytest.raises(ValueError, match="nspn_scale"):
        build_model(ModelConfig(nspn_scale=1))
