"""NSPN refinement: keeps contacts, identity without affinities, stable, ONNX parity."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from celldepth.training.modeling.deform import deform_conv2d_torch
from celldepth.training.modeling.nspn import NSPN, propagate, ring_footprint, sample_ring

torch.set_num_threads(1)


def _scene(seed: int, h: int = 24, w: int = 28) -> tuple[torch.Tensor, ...]:
    """init (1,1,H,W) µm in [0, 5], guide (1,8,H,W), sparse/weight with ~5 % pinned pixels."""
    gen = torch.Generator().manual_seed(seed)
    init = 5.0 * torch.rand(1, 1, h, w, generator=gen)
    guide = torch.randn(1, 8, h, w, generator=gen)
    weight = (torch.rand(1, 1, h, w, generator=gen) < 0.05).float()
    weight[0, 0, 3, 4] = 0.5  # a partial (footprint-edge) weight too
    sparse = weight.clone().bool().float() * (1.0 + 3.0 * torch.rand(1, 1, h, w, generator=gen))
    return init, guide, sparse, weight


def _aggressive(seed: int, iterations: int) -> NSPN:
    """An NSPN whose head produces large offsets and saturated affinities."""
    net = NSPN(8, iterations=iterations).eval()
    with torch.no_grad():
        net.head.weight.normal_(0.0, 3.0, generator=torch.Generator().manual_seed(seed))
    return net


def test_output_equals_contacts_where_weight_is_one() -> None:
    init, guide, sparse, weight = _scene(0)
    with torch.no_grad():
        out = _aggressive(1, 6)(init, guide, sparse, weight)
    pinned = weight == 1.0
    assert int(pinned.sum()) > 5
    torch.testing.assert_close(out[pinned], sparse[pinned])


def test_zero_affinities_are_identity() -> None:
    init, _, _, _ = _scene(2)
    offsets = 4.0 * torch.randn(1, 16, 24, 28, generator=torch.Generator().manual_seed(3))
    ring = ring_footprint(offsets)
    zero = torch.zeros_like(init)
    aff = torch.zeros(1, 8, 24 * 28)
    out = propagate(init, ring, aff, torch.ones(1, 1, 24 * 28), zero, zero, iterations=6)
    torch.testing.assert_close(out, init, rtol=0, atol=0)


def test_ring_sampling_matches_deformable_conv_semantics() -> None:
    """The precomputed ring sampler reads what DeformConv's ring taps read (zero outside)."""
    gen = torch.Generator().manual_seed(11)
    x = torch.randn(2, 1, 9, 13, generator=gen)
    offsets = 3.0 * torch.randn(2, 16, 9, 13, generator=gen)
    got = sample_ring(x, ring_footprint(offsets)).view(2, 8, 9, 13)
    off9 = torch.cat((offsets[:, :8], torch.zeros(2, 2, 9, 13), offsets[:, 8:]), dim=1)
    pick = torch.eye(9)[[0, 1, 2, 3, 5, 6, 7, 8]].view(8, 1, 3, 3)  # ring taps, centre skipped
    ref = deform_conv2d_torch(x, off9, pick, None, None, 1, 1, 1)
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)


def test_constant_map_stays_constant_up_to_the_border() -> None:
    """Off-image samples read zero; the centre weight compensates, so constants survive."""
    init = torch.full((1, 1, 24, 28), 2.5)
    _, guide, _, _ = _scene(4)
    zero = torch.zeros_like(init)
    with torch.no_grad():
        out = _aggressive(5, 6)(init, guide, zero, zero)
    torch.testing.assert_close(out, init, atol=1e-4, rtol=1e-5)


def test_stable_over_many_iterations() -> None:
    """Convex steps: the output never leaves the range of the initial map and the contacts."""
    init, guide, sparse, weight = _scene(6)
    lo = min(float(init.min()), float(sparse[weight > 0].min()))
    hi = max(float(init.max()), float(sparse[weight > 0].max()))
    for seed in range(3):
        with torch.no_grad():
            out = _aggressive(seed, 18)(init, guide, sparse, weight)
        assert torch.isfinite(out).all()
        assert lo - 1e-4 <= float(out.min()) and float(out.max()) <= hi + 1e-4


def test_propagation_spreads_contact_information() -> None:
    """A zero map with one pinned contact: neighbours move toward it, far pixels stay 0."""
    init = torch.zeros(1, 1, 24, 28)
    sparse, weight = torch.zeros_like(init), torch.zeros_like(init)
    sparse[0, 0, 12, 14], weight[0, 0, 12, 14] = 4.0, 1.0
    net = NSPN(8, iterations=6).eval()
    with torch.no_grad():
        out = net(init, torch.zeros(1, 8, 24, 28), sparse, weight)
    assert float(out[0, 0, 12, 15]) > 0.01
    assert float(out[0, 0, 0, 0]) == 0.0


def test_gradients_reach_head_and_gamma() -> None:
    init, guide, sparse, weight = _scene(7)
    net = NSPN(8, iterations=3).train()
    net(init, guide, sparse, weight).square().sum().backward()
    assert net.head.weight.grad is not None and float(net.head.weight.grad.abs().sum()) > 0
    assert net.gamma.grad is not None and float(net.gamma.grad.abs()) > 0


def test_onnx_export_matches_torch() -> None:
    init, guide, sparse, weight = _scene(8)
    net = _aggressive(9, 6)
    buf = io.BytesIO()
    names = ["init", "guide", "sparse", "weight"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net,
            (init, guide, sparse, weight),
            buf,  # type: ignore[arg-type]
            dynamo=False,
            opset_version=19,
            input_names=names,
            output_names=["depth"],
            autograd_inlining=False,
        )
    sess = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"])
    feeds = {n: t.numpy() for n, t in zip(names, (init, guide, sparse, weight), strict=True)}
    got = sess.run(None, feeds)[0]
    with torch.no_grad():
        ref = net(init, guide, sparse, weight).numpy()
    assert float(np.abs(got - ref).max()) < 1e-4


def test_iteration_sweep_scores_every_setting_from_contacts(tmp_path: Path) -> None:
    from dataclasses import asdict

    from celldepth.training.modeling.model import ModelConfig, build_model
    from celldepth.training.tuning.nspn_sweep import sweep
    from tests.training.tiny_scenes import write_dataset

    data = write_dataset(tmp_path / "data", count=2, seed=5)
    cfg = ModelConfig(width=8)
    ckpt = {"model": build_model(cfg).state_dict(), "model_config": asdict(cfg)}
    scores = sweep(ckpt, data, iterations=[0, 4], counts=[30], scenes=2)
    assert set(scores) == {(30, 0), (30, 4)}
    assert all(np.isfinite(v) and v >= 0 for v in scores.values())
    assert scores[(30, 0)] != scores[(30, 4)]


def test_sweep_takes_given_scenes_and_resamples_other_pixel_sizes(tmp_path: Path) -> None:
    from dataclasses import asdict

    from celldepth.core.dataset import Dataset
    from celldepth.training.modeling.model import ModelConfig, build_model
    from celldepth.training.tuning.nspn_sweep import sweep
    from tests.training.tiny_scenes import write_dataset

    data = write_dataset(tmp_path / "data", count=3, seed=6)
    names = list(Dataset(data).names)
    cfg = ModelConfig(width=8)
    ckpt = {"model": build_model(cfg).state_dict(), "model_config": asdict(cfg)}
    one = sweep(ckpt, data, [2], [20], scenes=3, val_names=names[:1])
    two = sweep(ckpt, data, [2], [20], scenes=3, val_names=names[1:])
    assert one != two  # other scenes, other score
    px = Dataset(data).meta.pixel_size_um
    coarse = {**ckpt, "train_config": {"pixel_size_um": 2 * px}}  # frames halved for the model
    half = sweep(coarse, data, [2], [20], scenes=3, val_names=names[:1])
    assert np.isfinite(half[(20, 2)]) and half != one


def test_residual_sweep_scores_no_correction_and_the_grid(tmp_path: Path) -> None:
    from celldepth.runtime.predictor import Predictor
    from celldepth.training.tuning.residual_sweep import grid, sweep
    from tests.service.conftest import write_tiny_model
    from tests.training.tiny_scenes import write_dataset

    data = write_dataset(tmp_path / "data", count=2, seed=5)
    model = Predictor.open(write_tiny_model(tmp_path / "tiny.onnx"), threads=1)
    variants = grid()[:4]
    scores = sweep(model, [data], None, [30, 60], 2, variants)
    assert set(scores) == {(k, n) for k in range(4) for n in (30, 60)}
    assert all(np.isfinite(v) and v >= 0 for v in scores.values())
    assert scores[(0, 30)] != scores[(1, 30)]  # the correction changes the held-out error
