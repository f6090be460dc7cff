"""Weak-supervision losses and the sample geometry they rely on."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from celldepth.training.config import TrainConfig
from celldepth.training.data.samples import crop_points, dihedral, dihedral_points, split_contacts
from celldepth.training.loop.losses import (
    LossWeights,
    contact_l1,
    edge_aware_smoothness,
    sample_at,
    weak_supervision_loss,
)
from celldepth.training.loop.runner import loss_weights


def test_sample_at_integer_pixels_and_midpoints() -> None:
    maps = torch.arange(12, dtype=torch.float32).reshape(1, 1, 3, 4)  # value = 4*y + x
    pts = torch.tensor([[[0.0, 0.0, 0], [3.0, 2.0, 0], [1.5, 0.5, 0]]])
    got = sample_at(maps, pts)
    assert torch.allclose(got, torch.tensor([[0.0, 11.0, 3.5]]))


def test_contact_l1_ignores_padding() -> None:
    maps = torch.zeros(1, 1, 8, 8)
    pts = torch.tensor([[[1.0, 1.0, 2.0], [2.0, 2.0, 100.0]]])
    mask = torch.tensor([[True, False]])
    assert contact_l1(maps, pts, mask).item() == pytest.approx(2.0)


def test_smoothness_zero_for_flat_and_weighted_down_at_edges() -> None:
    depth = torch.zeros(1, 1, 8, 8)
    depth[..., 4:] = 1.0  # a step between columns 3 and 4
    flat_image = torch.zeros(1, 1, 8, 8)
    edge_image = flat_image.clone()
    edge_image[..., 4:] = 1.0  # the image has an edge where the depth steps
    assert edge_aware_smoothness(torch.zeros(1, 1, 8, 8), flat_image, 10.0).item() == 0.0
    plain = edge_aware_smoothness(depth, flat_image, 10.0).item()
    at_edge = edge_aware_smoothness(depth, edge_image, 10.0).item()
    assert plain > 0.0
    assert at_edge < 0.01 * plain


def test_total_loss_zero_held_part_for_a_perfect_map() -> None:
    height = torch.rand(1, 1, 16, 16, generator=torch.Generator().manual_seed(0)) * 5
    held = torch.tensor([[[3.0, 4.0, float(height[0, 0, 4, 3])]]])
    given = torch.tensor([[[7.0, 9.0, float(height[0, 0, 9, 7])]]])
    batch = {
        "image": torch.zeros(1, 1, 16, 16),
        "held_points": held,
        "held_mask": torch.ones(1, 1, dtype=torch.bool),
        "input_points": given,
        "input_mask": torch.ones(1, 1, dtype=torch.bool),
    }
    outputs: dict[str, torch.Tensor | list[torch.Tensor]] = {
        "depth": height,
        "init": height,
        "aux": [height],
    }
    total, parts = weak_supervision_loss(outputs, batch, LossWeights(smooth=0.0))
    assert parts["heldout_l1"] == pytest.approx(0.0, abs=1e-6)
    assert total.item() == pytest.approx(0.0, abs=1e-6)
    wrong: dict[str, torch.Tensor | list[torch.Tensor]] = {
        "depth": height + 1.0,
        "init": height,
        "aux": [],
    }
    _, parts = weak_supervision_loss(wrong, batch, LossWeights())
    assert parts["heldout_l1"] == pytest.approx(1.0, abs=1e-5)


def test_split_contacts_disjoint_and_counted() -> None:
    rng = np.random.default_rng(0)
    points = np.column_stack([np.arange(300.0), np.zeros(300), np.arange(300.0)])
    for _ in range(20):
        given, held = split_contacts(points, 0.3, (30, 400), rng)
        assert len(held) == 90
        assert 30 <= len(given) <= 210
        assert not set(given[:, 0]) & set(held[:, 0])


@pytest.mark.parametrize("k", range(8))
def test_dihedral_moves_points_with_the_map(k: int) -> None:
    rng = np.random.default_rng(k)
    arr = rng.random((16, 16)).astype(np.float32)
    pts = np.column_stack([rng.integers(0, 16, 10), rng.integers(0, 16, 10), np.zeros(10)])
    pts = pts.astype(np.float64)
    pts[:, 2] = arr[pts[:, 1].astype(int), pts[:, 0].astype(int)]
    out, moved = dihedral(arr, k), dihedral_points(pts, k, 16)
    got = out[moved[:, 1].astype(int), moved[:, 0].astype(int)]
    np.testing.assert_allclose(got, moved[:, 2])


def test_crop_points_keeps_inside_and_shifts() -> None:
    pts = np.array([[5.0, 5.0, 1.0], [20.0, 20.0, 2.0], [12.0, 7.0, 3.0]])
    got = crop_points(pts, y0=4, x0=4, h=10, w=10)
    np.testing.assert_allclose(got, [[1.0, 1.0, 1.0], [8.0, 3.0, 3.0]])


def test_tip_disc_matches_the_simulators_contact_model() -> None:
    import numpy as np

    from celldepth.training.loop.losses import tip_disc_offsets, tip_max
    from celldepth.training.sim.contacts_sim import tip_max_map

    for px in (0.293, 0.1465, 0.6):
        offsets = tip_disc_offsets(0.5, px)
        height = np.random.default_rng(0).uniform(0, 5, (20, 24)).astype(np.float32)
        ours = tip_max(torch.from_numpy(height)[None, None], offsets)[0, 0].numpy()
        np.testing.assert_allclose(ours, tip_max_map(height, px, 0.5), atol=0)
    assert set(tip_disc_offsets(0.5, 0.293)) == {(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)}


def test_tip_max_contact_model_reads_the_rim_on_a_slope() -> None:
    from celldepth.training.loop.losses import tip_disc_offsets

    ramp = torch.arange(16, dtype=torch.float32).repeat(16, 1)[None, None]  # height = x (µm)
    pts = torch.tensor([[[5.0, 8.0, 6.0]]])  # a tip at x = 5 reads 6 on a slope of 1 µm/px
    mask = torch.ones(1, 1, dtype=torch.bool)
    batch = {
        "image": torch.zeros_like(ramp),
        "held_points": pts,
        "held_mask": mask,
        "input_points": pts[:, :0],
        "input_mask": mask[:, :0],
    }
    outputs = {"depth": ramp, "init": ramp, "aux": []}
    point = weak_supervision_loss(outputs, batch, LossWeights(smooth=0.0))[1]["heldout_l1"]
    tipped = LossWeights(smooth=0.0, tip_offsets=tip_disc_offsets(0.5, 0.293))
    assert point == pytest.approx(1.0)
    assert weak_supervision_loss(outputs, batch, tipped)[1]["heldout_l1"] == pytest.approx(0.0)


def test_loss_weight_defaults_are_the_train_configs() -> None:
    assert loss_weights(TrainConfig()) == LossWeights()
    assert loss_weights(TrainConfig(w_smooth=0.5)).smooth == 0.5
