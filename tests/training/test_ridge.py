"""Per-image ridge calibration (training/modeling/ridge.py): exact solve, a fit that reads only
the image, and the same map through ONNX Runtime."""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import pytest
import torch

from celldepth.training.export.onnx import parity, to_onnx_bytes
from celldepth.training.modeling.model import ModelConfig, build_model
from celldepth.training.modeling.ridge import RidgeCalibration, contact_cells, spd_solve

torch.set_num_threads(1)


def _contacts(b: int, size: int, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    sparse, weight = torch.zeros(b, 1, size, size), torch.zeros(b, 1, size, size)
    for i in range(b):
        xy = torch.randint(0, size, (n, 2), generator=gen)
        weight[i, 0, xy[:, 1], xy[:, 0]] = 1.0
        sparse[i, 0, xy[:, 1], xy[:, 0]] = torch.rand(n, generator=gen) * 5
    return sparse, weight


def test_spd_solve_matches_a_factorized_solve_and_its_gradient() -> None:
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(3, 12, 50, generator=gen, dtype=torch.float64)
    a = (x @ x.transpose(1, 2) / 50 + 0.05 * torch.eye(12, dtype=torch.float64)).requires_grad_()
    b = torch.randn(3, 12, 1, generator=gen, dtype=torch.float64, requires_grad=True)
    ours, ref = spd_solve(a, b), torch.linalg.solve(a, b)
    assert torch.allclose(ours, ref, atol=1e-10)
    g1 = torch.autograd.grad(ours.square().sum(), (a, b))
    g2 = torch.autograd.grad(ref.square().sum(), (a, b))
    assert all(torch.allclose(u, v, atol=1e-8) for u, v in zip(g1, g2, strict=True))


def test_contact_cells_pool_centre_pixels_only() -> None:
    sparse, weight = torch.zeros(1, 1, 8, 8), torch.zeros(1, 1, 8, 8)
    weight[0, 0, 1, 1], sparse[0, 0, 1, 1] = 1.0, 3.0
    weight[0, 0, 1, 2], sparse[0, 0, 1, 2] = 0.5, 9.0  # a footprint neighbour: not a centre
    weight[0, 0, 6, 5], sparse[0, 0, 6, 5] = 1.0, 2.0
    mask, height = contact_cells(sparse, weight, 4)
    assert mask[0, 0].tolist() == [[1.0, 0.0], [0.0, 1.0]]
    assert height[0, 0, 0, 0].item() == pytest.approx(3.0)
    assert height[0, 0, 1, 1].item() == pytest.approx(2.0)


def test_a_height_linear_in_the_features_is_recovered_from_the_contacts() -> None:
    """Features that determine the height: the fit at ~60 contacts reproduces it everywhere."""
    torch.manual_seed(0)
    calib = RidgeCalibration((4, 4, 4, 4), features=4).eval()
    with torch.no_grad():
        calib.ridge.fill_(-12.0)  # λ ≈ 6e-6: plain least squares
    size = 64
    feats = [torch.randn(2, 4, size // s, size // s) for s in (2, 4, 8, 16)]
    phi = calib.features(feats)  # (2, 4, 16, 16)
    truth = 2.0 + phi[:, :1] * 0.7 - phi[:, 2:3] * 0.3  # µm at 1/4
    full = torch.nn.functional.interpolate(truth, size=(size, size), mode="nearest")
    weight = torch.zeros(2, 1, size, size)
    weight[:, :, 1::8, 2::8] = 1.0  # one centre per 8×8: 64 contacts, one per coarse cell
    got = calib(feats, full * weight, weight)
    expect = torch.nn.functional.interpolate(
        truth, size=(size, size), mode="bilinear", align_corners=False
    )
    assert torch.allclose(got, expect, atol=1e-3)


def test_the_fit_reads_the_image_only_through_its_features() -> None:
    """The features take the image encoder's maps only (no contact reaches them); the map
    changes with the contacts and with the image, and is the network's "calibrated" output."""
    torch.manual_seed(1)
    net = build_model(ModelConfig(width=8, nspn_iterations=1, calibration=6)).eval()
    assert net.calibration is not None
    image = torch.randn(1, 1, 64, 64)
    sparse, weight = _contacts(1, 64, 40, 0)
    feats = net.image_encoder(image)
    phi = net.calibration.features(feats)
    sparse2, weight2 = _contacts(1, 64, 40, 5)
    assert phi.shape == (1, 6, 16, 16)
    a = net.calibration(feats, sparse, weight)
    b = net.calibration(feats, sparse2, weight2)
    c = net.calibration(net.image_encoder(torch.randn(1, 1, 64, 64)), sparse, weight)
    assert not torch.allclose(a, b) and not torch.allclose(a, c)
    out = net(image, sparse, weight, torch.zeros_like(image))
    assert torch.equal(out["calibrated"], a)


def test_an_old_config_builds_the_network_without_calibration() -> None:
    net = build_model(ModelConfig(width=8))
    assert net.calibration is None
    assert net.depth_encoder.s1[0].in_channels == 3
    assert build_model(ModelConfig(width=8, calibration=4)).depth_encoder.s1[0].in_channels == 4


def test_the_exported_graph_computes_the_same_calibrated_depth() -> None:
    torch.manual_seed(2)
    cfg = ModelConfig(width=8, nspn_iterations=2, uncertainty=True, calibration=6)
    net = build_model(cfg).eval()
    with torch.no_grad():  # non-zero heads so the calibrated channel reaches the depth
        for name, p in net.named_parameters():
            if "heads" in name or "depth_encoder.s1" in name:
                p.add_(torch.randn_like(p) * 0.05)
    exported = build_model(ModelConfig(**{**cfg.__dict__, "deform_impl": "onnx"})).eval()
    exported.load_state_dict(net.state_dict())
    session = ort.InferenceSession(to_onnx_bytes(exported), providers=["CPUExecutionProvider"])
    diffs = parity(session, net, 0.293, 0.5, seed=0)
    assert max(d for _, d in diffs) < 1e-3
    assert np.isfinite([d for _, d in diffs]).all()
