"""Tests for celldepth.core.baselines: the classical fills and their registry."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core import augment, baselines
from celldepth.core.ellipses import cell_ellipses
from celldepth.core.errors import InvalidInput
from celldepth.core.planner import plan
from celldepth.core.segment import segment_cells
from tests.core.scenes import Scene, make_scene

SHAPE = (60, 80)
PX = 0.293  # µm per pixel of a 20× objective, the scale the scenes are drawn at


def _random_points(n: int, shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    h, w = shape
    xy = np.column_stack([rng.uniform(0, w - 1, n), rng.uniform(0, h - 1, n)])
    return np.column_stack([xy, rng.uniform(0, 5, n)])


def _plane(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 0.7 + 0.013 * x - 0.021 * y


@pytest.fixture(scope="module")
def scene() -> Scene:
    return make_scene((240, 320), n_cells=4, seed=3, radius=(24, 36), gap=20)


def test_registry_and_unknown_method() -> None:
    assert set(baselines.FILLS) == {"nearest", "delaunay", "bilinear", "ellipse", "edge-aware"}
    with pytest.raises(InvalidInput) as err:
        baselines.fill("kriging", _random_points(5, SHAPE), SHAPE, pixel_size_um=PX)
    assert err.value.errors[0].field == "method"
    assert all(m in err.value.errors[0].reason for m in baselines.FILLS)


@pytest.mark.parametrize("method", ["nearest", "delaunay", "bilinear"])
def test_image_free_fills_shape_dtype_finite(method: str) -> None:
    out = baselines.fill(method, _random_points(30, SHAPE), SHAPE, pixel_size_um=PX)
    assert out.shape == SHAPE and out.dtype == np.float32 and np.isfinite(out).all()


def test_bad_points_name_contacts() -> None:
    with pytest.raises(InvalidInput) as err:
        baselines.fill("nearest", np.zeros((0, 3)), SHAPE, pixel_size_um=PX)
    assert err.value.errors[0].field == "contacts"


def test_nearest_matches_brute_force() -> None:
    pts = _random_points(25, SHAPE, seed=4)
    pts[:, :2] = np.rint(pts[:, :2]) + 0.25  # off-grid, but rounding is unambiguous
    out = baselines.fill("nearest", pts, SHAPE, pixel_size_um=PX)
    ys, xs = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    d2 = (xs[..., None] - np.rint(pts[:, 0])) ** 2 + (ys[..., None] - np.rint(pts[:, 1])) ** 2
    ranked = np.sort(d2, axis=-1)
    clear = ranked[..., 0] < ranked[..., 1]  # no tie between two contacts
    expected = pts[np.argmin(d2, axis=-1), 2].astype(np.float32)
    np.testing.assert_array_equal(out[clear], expected[clear])
    assert clear.mean() > 0.9


def test_nearest_averages_contacts_in_one_pixel() -> None:
    pts = np.array([[10.1, 10.0, 1.0], [9.9, 10.2, 3.0], [60.0, 40.0, 0.0]])
    out = baselines.fill("nearest", pts, SHAPE, pixel_size_um=PX)
    assert out[10, 10] == pytest.approx(2.0) and out[40, 60] == 0.0


def test_delaunay_is_global_fill() -> None:
    pts = _random_points(40, SHAPE, seed=5)
    np.testing.assert_array_equal(
        baselines.fill("delaunay", pts, SHAPE, pixel_size_um=PX), augment.global_fill(pts, SHAPE)
    )


@pytest.mark.parametrize("n", [3, 12, 300])
def test_bilinear_reproduces_a_plane_everywhere(n: int) -> None:
    pts = _random_points(n, SHAPE, seed=n)
    pts[:, 2] = _plane(pts[:, 0], pts[:, 1])
    ys, xs = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    out = baselines.fill("bilinear", pts, SHAPE, pixel_size_um=PX)
    np.testing.assert_allclose(out, _plane(xs, ys), atol=1e-4)


def test_bilinear_plane_from_one_corner_extends_linearly() -> None:
    pts = _random_points(40, (15, 20), seed=2)  # all contacts in the top-left corner
    pts[:, 2] = _plane(pts[:, 0], pts[:, 1])
    ys, xs = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    np.testing.assert_allclose(
        baselines.fill("bilinear", pts, SHAPE, pixel_size_um=PX), _plane(xs, ys), atol=1e-3
    )


def test_bilinear_grid_and_smooth_surface() -> None:
    assert baselines.bilinear_grid(300, (480, 640)) == (14, 11)
    assert baselines.bilinear_grid(3, (480, 640)) == (2, 2)
    pts = _random_points(400, SHAPE, seed=9)
    bump = lambda x, y: 2.0 * np.exp(-((x - 40) ** 2 + (y - 30) ** 2) / 600.0)  # noqa: E731
    pts[:, 2] = bump(pts[:, 0], pts[:, 1])
    ys, xs = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    err = np.abs(baselines.fill("bilinear", pts, SHAPE, pixel_size_um=PX) - bump(xs, ys)).mean()
    assert err < 0.05  # a smooth surface is fitted, not just the mean (≈ 0.5 µm off)


def test_ellipse_needs_matching_image() -> None:
    pts = _random_points(10, SHAPE)
    with pytest.raises(InvalidInput) as err:
        baselines.fill("ellipse", pts, SHAPE, pixel_size_um=PX)
    assert err.value.errors[0].field == "image"
    with pytest.raises(InvalidInput):
        baselines.fill("ellipse", pts, SHAPE, np.zeros((10, 10), np.uint8), pixel_size_um=PX)


def test_ellipse_domes_take_five_point_heights(scene: Scene) -> None:
    ellipses = cell_ellipses(segment_cells(scene.image, pixel_size_um=PX))
    assert ellipses
    rows = []
    for k, ell in enumerate(ellipses):
        five = ell.five_points()
        rows += [(x, y, 2.0 + k) for x, y in five]
    rows += [(3.0, 3.0, 0.2), (316.0, 3.0, 0.2), (3.0, 236.0, 0.3)]
    out = baselines.fill(
        "ellipse", np.array(rows), scene.image.shape, scene.image, pixel_size_um=PX
    )
    for k, ell in enumerate(ellipses):
        assert out[round(ell.cy), round(ell.cx)] == pytest.approx(2.0 + k, abs=1e-5)
        # flat top: half-way out the height is still within 1 % of the dome
        x, y = ell.five_points()[1]
        assert out[round(y), round(x)] == pytest.approx(2.0 + k, rel=0.01)
    assert out[0, 0] == pytest.approx(0.2)  # substrate: median of outside contacts


def test_ellipse_on_bare_image_is_substrate_level() -> None:
    rng = np.random.default_rng(0)
    image = np.clip(rng.normal(120, 3, SHAPE), 0, 255).astype(np.uint8)
    pts = np.array([[5.0, 5.0, 0.1], [70.0, 50.0, 0.3], [40.0, 20.0, 0.2]])
    np.testing.assert_allclose(baselines.fill("ellipse", pts, SHAPE, image, pixel_size_um=PX), 0.2)


def test_ellipse_beats_interpolation_at_five_points_per_cell(scene: Scene) -> None:
    count = 5 * len(scene.cells)
    targets = plan(scene.image, count, "ellipse5", seed=0, tip_diameter_um=0.5, pixel_size_um=PX)
    pts = np.array([(t.x, t.y, scene.height[t.y, t.x]) for t in targets], float)
    fills = {
        m: baselines.fill(m, pts, scene.height.shape, scene.image, pixel_size_um=PX)
        for m in baselines.FILLS
    }
    mae = {m: float(np.abs(depth - scene.height).mean()) for m, depth in fills.items()}
    assert mae["ellipse"] < 0.5
    assert mae["ellipse"] < min(mae["nearest"], mae["delaunay"], mae["bilinear"])


def test_ellipse_domes_are_the_cells_segmented_at_the_given_pixel_size(scene: Scene) -> None:
    """The same blobs are smaller cells at 0.15 µm/px than at 0.6 µm/px (some fall under the
    minimum cell area): the fill is the substrate level outside exactly the ellipses of the
    segmentation at its own pixel size."""
    rows = [(x, y, scene.height[y, x]) for y in range(8, 240, 24) for x in range(8, 320, 24)]
    pts = np.array(rows, float)
    ys, xs = np.indices(scene.image.shape)
    cells, maps = {}, {}
    for px in (0.15, 0.6):
        ellipses = cell_ellipses(segment_cells(scene.image, pixel_size_um=px))
        inside = np.zeros(scene.image.shape, bool)
        for ell in ellipses:
            inside |= ell.radius(xs, ys) < 1
        z0 = np.median(pts[~inside[pts[:, 1].astype(int), pts[:, 0].astype(int)], 2])
        maps[px] = baselines.fill("ellipse", pts, scene.image.shape, scene.image, pixel_size_um=px)
        np.testing.assert_allclose(maps[px][~inside], z0, atol=1e-6)
        cells[px] = len(ellipses)
    assert 0 < cells[0.15] < cells[0.6] == len(scene.cells)
    assert not np.allclose(maps[0.15], maps[0.6])


def test_fill_needs_the_pixel_size() -> None:
    with pytest.raises(TypeError, match="pixel_size_um"):
        baselines.fill("nearest", _random_points(5, SHAPE), SHAPE)  # type: ignore[call-arg]
