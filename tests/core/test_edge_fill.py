"""Tests for celldepth.core.edge_fill: the edge-aware fill and its registry entry."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core import augment, baselines, edge_fill
from celldepth.core.errors import InvalidInput
from celldepth.core.metrics import sample_bilinear
from celldepth.core.preprocess import normalize_image
from tests.core.scenes import Scene, make_scene

PX = 0.293
SHAPE = (96, 128)
EDGE_X = 80  # the step image's edge: columns < EDGE_X dark and 0 µm, the rest bright and 3 µm


@pytest.fixture(scope="module")
def scene() -> Scene:
    return make_scene((120, 160), n_cells=3, seed=5, radius=(18, 26), gap=16)


def _integer_contacts(n: int, shape: tuple[int, int], seed: int) -> np.ndarray:
    """(n, 2) distinct integer pixel positions x, y."""
    h, w = shape
    flat = np.random.default_rng(seed).choice(h * w, size=n, replace=False)
    return np.column_stack([flat % w, flat // w]).astype(np.float64)


def _sampled(field: np.ndarray, xy: np.ndarray) -> np.ndarray:
    xi, yi = xy[:, 0].astype(int), xy[:, 1].astype(int)
    return np.column_stack([xy, field[yi, xi]])


def _dome(shape: tuple[int, int]) -> np.ndarray:
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    return (2.0 + 1.5 * np.exp(-((xs - 60) ** 2 + (ys - 50) ** 2) / (2 * 30.0**2))).astype(
        np.float32
    )


def _step() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(noisy uint8 image, true height µm, contacts on a grid none of which is within 12 px
    of the edge): two plateaus that an image edge separates."""
    h, w = SHAPE
    xs = np.mgrid[0:h, 0:w][1]
    rng = np.random.default_rng(2)
    image = np.clip(np.where(xs < EDGE_X, 60.0, 190.0) + rng.normal(0, 4, SHAPE), 0, 255)
    height = np.where(xs < EDGE_X, 0.0, 3.0).astype(np.float32)
    grid = [(x, y) for y in range(6, h, 18) for x in range(8, w, 20)]
    return image.astype(np.uint8), height, np.array([(x, y, height[y, x]) for x, y in grid])


def test_exact_at_integer_contacts_and_close_between_pixels(scene: Scene) -> None:
    shape = scene.image.shape
    pts = _sampled(scene.height, _integer_contacts(80, shape, seed=1))
    out = edge_fill.fill(pts, shape, scene.image)
    at = out[pts[:, 1].astype(int), pts[:, 0].astype(int)]
    np.testing.assert_allclose(at, pts[:, 2], atol=1e-4)
    shifted = pts.copy()
    shifted[:, :2] += 0.3  # off the pixel centres: bilinear sampling of the map
    near = sample_bilinear(edge_fill.fill(shifted, shape, scene.image), shifted[:, :2])
    assert np.abs(near - shifted[:, 2]).max() < 0.1


def test_flat_image_gives_a_smooth_interpolant_whatever_its_level() -> None:
    """No edges: every affinity is 1, the image's level does not matter, and the fill of a
    smooth dome is close to it and smoother than the piecewise-linear Delaunay fill."""
    flat = np.full(SHAPE, 128, np.uint8)
    wh, wv = edge_fill.affinities(normalize_image(flat), edge_fill.PARAMS)
    assert (wh == 1).all() and (wv == 1).all()
    truth = _dome(SHAPE)
    pts = _sampled(truth, _integer_contacts(60, SHAPE, seed=0))
    out = edge_fill.fill(pts, SHAPE, flat)
    np.testing.assert_array_equal(out, edge_fill.fill(pts, SHAPE, np.full(SHAPE, 30, np.uint8)))
    assert np.abs(out - truth).mean() < 0.1

    def bend(a: np.ndarray) -> float:  # mean |discrete Laplacian|, µm per px²
        return float(
            np.abs(
                a[1:-1, 2:] + a[1:-1, :-2] + a[2:, 1:-1] + a[:-2, 1:-1] - 4 * a[1:-1, 1:-1]
            ).mean()
        )

    assert bend(out) < 0.8 * bend(augment.global_fill(pts, SHAPE))


def test_equal_contacts_give_that_height_everywhere(scene: Scene) -> None:
    pts = np.column_stack([_integer_contacts(30, scene.image.shape, seed=3), np.full(30, 1.7)])
    out = edge_fill.fill(pts, scene.image.shape, scene.image)
    np.testing.assert_allclose(out, 1.7, atol=1e-4)


def test_a_step_edge_is_not_smeared_where_delaunay_smears_it() -> None:
    image, height, pts = _step()
    out = edge_fill.fill(pts, SHAPE, image)
    tri = augment.global_fill(pts, SHAPE)
    xs = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]][1]
    far = np.abs(xs - (EDGE_X - 0.5)) > 6  # beyond the node spacing of the grid
    band = np.abs(xs - (EDGE_X - 0.5)) < 20
    assert np.abs(out - height)[far].max() < 0.1 < 0.5 < np.abs(tri - height)[far].max()
    assert np.abs(out - height)[band].mean() < 0.5 * np.abs(tri - height)[band].mean()


@pytest.mark.parametrize(
    ("shape", "channels", "dtype"),
    [((37, 53), None, np.uint8), ((96, 128), 3, np.uint8), ((30, 21), None, np.uint16)],
)
def test_shape_dtype_and_finite(
    shape: tuple[int, int], channels: int | None, dtype: type[np.integer]
) -> None:
    rng = np.random.default_rng(4)
    size = (*shape, channels) if channels else shape
    image = rng.integers(0, np.iinfo(dtype).max, size=size).astype(dtype)
    pts = np.column_stack([_integer_contacts(12, shape, seed=5), rng.uniform(0, 6, 12)])
    out = edge_fill.fill(pts, shape, image)
    assert out.shape == shape and out.dtype == np.float32 and np.isfinite(out).all()


def test_one_contact_or_contacts_on_a_line(scene: Scene) -> None:
    shape = scene.image.shape
    one = edge_fill.fill(np.array([[40.0, 30.0, 2.5]]), shape, scene.image)
    np.testing.assert_allclose(one, 2.5, atol=1e-4)
    line = np.array([[10.0 + 20 * i, 60.0, 0.5 * i] for i in range(6)])
    out = edge_fill.fill(line, shape, scene.image)
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out[60, line[:, 0].astype(int)], line[:, 2], atol=1e-4)


def test_deterministic(scene: Scene) -> None:
    pts = _sampled(scene.height, _integer_contacts(50, scene.image.shape, seed=6))
    first = edge_fill.fill(pts, scene.image.shape, scene.image)
    np.testing.assert_array_equal(first, edge_fill.fill(pts.copy(), scene.image.shape, scene.image))


def test_the_network_hook_takes_the_normalized_image(scene: Scene) -> None:
    """fill_normalized: global_fill's (points, shape) plus the normalized image that
    preprocess.network_inputs already holds; the same map as fill of the raw image."""
    pts = _sampled(scene.height, _integer_contacts(40, scene.image.shape, seed=8))
    shape = scene.image.shape
    norm = normalize_image(scene.image)
    hooked = edge_fill.fill_normalized(pts, shape, norm)
    assert hooked.shape == augment.global_fill(pts, shape).shape == shape
    np.testing.assert_array_equal(hooked, edge_fill.fill(pts, shape, scene.image))
    with pytest.raises(InvalidInput):
        edge_fill.fill_normalized(pts, (shape[0] + 1, shape[1]), norm)


def test_registered_and_served_like_the_other_fills(scene: Scene) -> None:
    pts = _sampled(scene.height, _integer_contacts(40, scene.image.shape, seed=7))
    shape = scene.image.shape
    served = baselines.fill("edge-aware", pts, shape, scene.image, pixel_size_um=PX)
    np.testing.assert_array_equal(served, edge_fill.fill(pts, shape, scene.image))
    nan_row = np.vstack([pts, [[np.nan, 3.0, 1.0]]])
    np.testing.assert_array_equal(
        baselines.fill("edge-aware", nan_row, shape, scene.image, pixel_size_um=PX), served
    )


@pytest.mark.parametrize(
    ("points", "image", "field"),
    [
        (np.array([[1.0, 2.0, 0.5]] * 3), None, "image"),
        (np.array([[1.0, 2.0, 0.5]] * 3), np.zeros((10, 12), np.uint8), "image"),
        (np.zeros((0, 3)), np.zeros(SHAPE, np.uint8), "contacts"),
        (np.zeros((4, 2)), np.zeros(SHAPE, np.uint8), "contacts"),
        (np.full((3, 3), np.nan), np.zeros(SHAPE, np.uint8), "points"),
    ],
)
def test_bad_input_names_the_field(
    points: np.ndarray, image: np.ndarray | None, field: str
) -> None:
    with pytest.raises(InvalidInput) as err:
        baselines.fill("edge-aware", points, SHAPE, image, pixel_size_um=PX)
    assert err.value.errors[0].field == field
