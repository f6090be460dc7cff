"""The distillation teacher's torch ensemble (celldepth.training.loop.distill) is the engine's:
the same
transforms as celldepth.core.symmetry and the same mean as the served ONNX pipeline
(celldepth.runtime.predictor) on a tiny exported network."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from celldepth.core import contacts, preprocess, symmetry
from celldepth.runtime.predictor import Predictor
from celldepth.training.export import onnx as export
from celldepth.training.loop import distill

SHAPE = (32, 64)  # multiples of the pad multiple, transposed too: the served run pads nothing


class _Mix(torch.nn.Module):
    """A tiny non-symmetric network with the model's call signature ("depth" output)."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.conv = torch.nn.Conv2d(4, 1, 3, padding=1)

    def forward(self, *maps: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"depth": self.conv(torch.cat(maps, 1))}


def test_torch_transforms_move_the_pixels_numpy_moves() -> None:
    arr = np.random.default_rng(0).random((2, 3, 5, 7)).astype(np.float32)
    x = torch.from_numpy(arr)
    for sym in symmetry.MODES["d4"]:
        moved = distill.forward(sym, x)
        np.testing.assert_array_equal(moved.numpy(), sym.forward(arr))
        np.testing.assert_array_equal(distill.inverse(sym, moved).numpy(), arr)


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> tuple[_Mix, Predictor]:
    """The tiny network and its ONNX export (project metadata) opened as the engine opens it."""
    net = _Mix().eval()
    props = export.metadata({"train_config": {}}, {}, "mix", "0.0.0", 19)
    path = tmp_path_factory.mktemp("mix") / "mix.onnx"
    path.write_bytes(export.attach_metadata(export.to_onnx_bytes(net), props).SerializeToString())
    return net, Predictor.open(path, 1)


@pytest.mark.parametrize("mode", list(symmetry.MODES))
def test_torch_ensemble_matches_the_served_onnx_ensemble(
    served: tuple[_Mix, Predictor], mode: str
) -> None:
    net, predictor = served
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, SHAPE, dtype=np.uint8)
    flat = rng.choice(SHAPE[0] * SHAPE[1], 40, replace=False)
    points = np.column_stack([flat % SHAPE[1], flat // SHAPE[1], rng.uniform(0, 5, 40)])
    card = predictor.card
    cset = contacts.validate(points.astype(np.float64), SHAPE)
    got = predictor.predict_raw(image, cset, card.pixel_size_um, tta=mode).depth
    inputs = preprocess.network_inputs(image, cset.points, card.tip_diameter_um, card.pixel_size_um)
    batch = {k: torch.from_numpy(v) for k, v in inputs.items()}
    teacher = distill.ensemble(net, batch, mode)
    assert teacher.dtype == torch.float32 and teacher.shape == (1, 1, *SHAPE)
    np.testing.assert_allclose(teacher.numpy()[0, 0], got, rtol=0, atol=1e-5)
    with torch.no_grad():
        one = net(*batch.values())["depth"].numpy()[0, 0]
    if mode != "none":  # the passes differ, so agreeing is not trivial
        assert float(np.abs(got - one).max()) > 1e-3
