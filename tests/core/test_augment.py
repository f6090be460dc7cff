"""Local spread and global fill."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import Delaunay

from celldepth.core import raster
from celldepth.core.augment import footprint, footprint_radius_px, global_fill, local_spread
from celldepth.core.delaunay_jit import triangulate
from celldepth.core.errors import InvalidInput

RIG = {"tip_diameter_um": 0.5, "pixel_size_um": 0.293}  # the paper's tip on a 20× objective
E1 = math.exp(-1 / (2 * (0.25 / 0.293) ** 2))  # edge-neighbour weight on RIG
E2 = E1**2  # corner weight


# --- footprint / local spread ------------------------------------------------------------


def test_footprint_radius_from_tip_and_pixel() -> None:
    assert footprint_radius_px(**RIG) == pytest.approx(0.5 / 0.293 / 2)
    assert footprint_radius_px(tip_diameter_um=1.0, pixel_size_um=0.1) == pytest.approx(5.0)


@pytest.mark.parametrize(("tip", "px"), [(0.0, 0.293), (0.5, -1.0), (math.nan, 0.293)])
def test_footprint_radius_rejects_bad_values(tip: float, px: float) -> None:
    with pytest.raises(InvalidInput, match="must be a positive number"):
        footprint_radius_px(tip_diameter_um=tip, pixel_size_um=px)


def test_footprint_is_3x3_on_the_rig_with_gaussian_weights() -> None:
    dx, dy, w = footprint(footprint_radius_px(**RIG))
    got = {(int(a), int(b)): float(c) for a, b, c in zip(dx, dy, w, strict=True)}
    assert set(got) == {(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)}
    assert got[(0, 0)] == 1.0
    assert got[(1, 0)] == pytest.approx(E1) and got[(0, -1)] == pytest.approx(E1)
    assert got[(1, 1)] == pytest.approx(E2)


def test_footprint_grows_with_magnification_and_shrinks_to_one_pixel() -> None:
    radius = footprint_radius_px(tip_diameter_um=0.5, pixel_size_um=0.1465)  # 40x: 1.71 px
    dx, _, _ = footprint(radius)
    assert dx.size == 21  # 5x5 without the corners the tip disc does not reach
    assert footprint(0.3)[0].size == 1


def test_local_spread_single_contact() -> None:
    depth, weight = local_spread(np.array([[10.2, 20.4, 3.0]]), (40, 30), **RIG)
    assert depth.dtype == np.float32 and weight.dtype == np.float32
    assert depth.shape == (40, 30)
    assert np.count_nonzero(weight) == 9
    np.testing.assert_array_equal(depth[19:22, 9:12], np.full((3, 3), 3.0, np.float32))
    assert weight[20, 10] == 1.0
    assert weight[20, 11] == pytest.approx(E1, rel=1e-6)
    assert weight[21, 11] == pytest.approx(E2, rel=1e-6)
    assert depth.sum() == pytest.approx(27.0)


def test_local_spread_overlap_larger_weight_wins() -> None:
    pts = np.array([[10, 10, 1.0], [11, 10, 2.0]])
    depth, weight = local_spread(pts, (20, 20), **RIG)
    assert depth[10, 10] == 1.0 and depth[10, 11] == 2.0  # own pixels (weight 1) win
    assert weight[10, 10] == 1.0 and weight[10, 11] == 1.0
    assert depth[10, 12] == 2.0 and depth[10, 9] == 1.0
    assert np.count_nonzero(weight) == 12


def test_local_spread_tie_goes_to_nearer_contact_regardless_of_order() -> None:
    pts = np.array([[10.0, 10, 1.0], [12.2, 10, 2.0]])  # both own pixel 11 with weight E1
    for order in (pts, pts[::-1]):
        depth, weight = local_spread(order, (20, 20), **RIG)
        assert depth[10, 11] == 1.0
        assert weight[10, 11] == pytest.approx(E1, rel=1e-6)


def test_local_spread_clips_at_image_edges_and_ignores_non_finite() -> None:
    pts = np.array([[-0.5, -0.4, 2.0], [np.nan, 3, 1.0], [5, 5, np.inf]])
    depth, weight = local_spread(pts, (8, 8), **RIG)
    assert np.count_nonzero(weight) == 4
    assert depth[0, 0] == 2.0 and weight[0, 0] == 1.0


def test_local_spread_empty_and_bad_shape() -> None:
    depth, weight = local_spread(np.zeros((0, 3)), (4, 5), **RIG)
    assert not depth.any() and not weight.any()
    with pytest.raises(InvalidInput, match=r"expected an \(N, 3\) array"):
        local_spread(np.zeros((3, 2)), (4, 5), **RIG)


# --- global fill -------------------------------------------------------------------------


def _grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    return xs.astype(np.float64), ys.astype(np.float64)


def _random_points(
    rng: np.random.Generator, n: int, shape: tuple[int, int], integer: bool
) -> np.ndarray:
    h, w = shape
    if integer:
        flat = rng.choice(h * w, size=n, replace=False)
        xy = np.stack([flat % w, flat // w], axis=1).astype(np.float64)
    else:
        xy = np.stack([rng.uniform(0, w - 1, n), rng.uniform(0, h - 1, n)], axis=1)
    return np.concatenate([xy, rng.uniform(0, 6, (n, 1))], axis=1)


def _nearest_boundary_value(points: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Independent reference: value at the nearest point of the Delaunay boundary."""
    tri = Delaunay(points[:, :2])
    edges = tri.convex_hull
    p, q = points[edges[:, 0], :2], points[edges[:, 1], :2]
    zp, zq = points[edges[:, 0], 2], points[edges[:, 1], 2]
    out = np.empty(len(query))
    for i, pt in enumerate(query):
        d = q - p
        t = np.clip(((pt - p) * d).sum(1) / (d * d).sum(1), 0, 1)
        k = np.argmin((((p + t[:, None] * d) - pt) ** 2).sum(1))
        out[i] = zp[k] + t[k] * (zq[k] - zp[k])
    return out


def _force_path(monkeypatch: pytest.MonkeyPatch, path: str) -> None:
    """Make global_fill take one of its three paths (see raster.fill_points)."""
    if path in ("qhull", "vectorized"):  # the compiled triangulation declines
        monkeypatch.setattr(raster, "triangulate", lambda xy: None)
    if path == "vectorized":  # ... and so does the compiled scanline pass
        monkeypatch.setattr(raster, "fill_triangulation", lambda *args: None)


@pytest.mark.parametrize("path", ["compiled", "qhull", "vectorized"])
@pytest.mark.parametrize("integer", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_global_fill_equals_linearnd_inside_hull(
    seed: int, integer: bool, path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    _force_path(monkeypatch, path)
    shape = (96, 128)
    pts = _random_points(np.random.default_rng(seed), 60, shape, integer)
    fill = global_fill(pts, shape)
    assert fill.dtype == np.float32 and fill.shape == shape
    ref = LinearNDInterpolator(pts[:, :2], pts[:, 2])(*_grid(shape))
    inside = np.isfinite(ref)
    assert inside.mean() > 0.5
    assert np.abs(fill[inside] - ref[inside]).max() < 1e-4


def _grid_contacts() -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(5, 80, 10.0), np.arange(3, 60, 8.0))
    rng = np.random.default_rng(3)
    return np.stack([gx.ravel(), gy.ravel(), rng.uniform(0, 5, gx.size)], axis=1)


@pytest.mark.parametrize("path", ["qhull", "vectorized"])
def test_global_fill_grid_contacts_with_cocircular_ties_match_linearnd(
    path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    _force_path(monkeypatch, path)
    shape = (60, 80)
    pts = _grid_contacts()
    ref = LinearNDInterpolator(pts[:, :2], pts[:, 2])(*_grid(shape))
    inside = np.isfinite(ref)
    assert np.abs(global_fill(pts, shape)[inside] - ref[inside]).max() < 1e-4


def _on_triangles(pts: np.ndarray, simplices: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Independent reference: matplotlib's linear interpolation on the given triangles."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    tri = Triangulation(pts[:, 0], pts[:, 1], simplices)
    gx, gy = _grid(shape)
    return np.ma.filled(LinearTriInterpolator(tri, pts[:, 2])(gx, gy), np.nan)


@pytest.mark.parametrize("kind", ["grid", "random"])
def test_compiled_fill_on_exact_ties_interpolates_its_delaunay_triangles_in_any_order(
    kind: str,
) -> None:
    shape = (60, 80) if kind == "grid" else (240, 320)
    if kind == "grid":
        pts = _grid_contacts()
    else:
        pts = _random_points(np.random.default_rng(11), 500, shape, integer=True)
    found = triangulate(pts[:, :2])
    assert found is not None  # exact ties are broken, not handed to qhull
    ref = _on_triangles(pts, found[0], shape)
    inside = np.isfinite(ref)
    fill = global_fill(pts, shape)
    assert np.abs(fill[inside] - ref[inside]).max() < 1e-4
    assert (
        inside.sum()
        == np.isfinite(LinearNDInterpolator(pts[:, :2], pts[:, 2])(*_grid(shape))).sum()
    )
    perm = np.random.default_rng(0).permutation(len(pts))
    np.testing.assert_array_equal(global_fill(pts[perm], shape), fill)  # order-independent


@pytest.mark.parametrize("path", ["compiled", "qhull", "vectorized"])
def test_global_fill_outside_hull_is_nearest_boundary_value(
    path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    _force_path(monkeypatch, path)
    shape = (50, 70)
    pts = _random_points(np.random.default_rng(4), 12, shape, integer=False)
    pts[:, :2] = pts[:, :2] * 0.5 + [17, 12]  # hull well inside the image
    fill = global_fill(pts, shape)
    xs, ys = _grid(shape)
    outside = ~np.isfinite(LinearNDInterpolator(pts[:, :2], pts[:, 2])(xs, ys))
    query = np.stack([xs[outside], ys[outside]], axis=1)
    ref = _nearest_boundary_value(pts, query)
    assert np.abs(fill[outside] - ref).max() < 1e-4


@pytest.mark.parametrize("seed", [5, 6])
def test_global_fill_is_continuous_everywhere(seed: int) -> None:
    """Neighbouring pixels differ by at most the steepest triangle slope (Lipschitz)."""
    shape = (80, 100)
    pts = _random_points(np.random.default_rng(seed), 15, shape, integer=bool(seed % 2))
    pts[:, :2] = pts[:, :2] * 0.6 + [20, 16]
    fill = global_fill(pts, shape).astype(np.float64)
    tri = Delaunay(pts[:, :2])
    grads = np.linalg.norm(
        tri.transform[:, :2].transpose(0, 2, 1)
        @ np.stack([pts[tri.simplices[:, i], 2] - pts[tri.simplices[:, 2], 2] for i in (0, 1)], 1)[
            ..., None
        ],
        axis=1,
    )
    lipschitz = float(grads.max())
    assert np.abs(np.diff(fill, axis=0)).max() <= lipschitz * 1.0001 + 1e-5
    assert np.abs(np.diff(fill, axis=1)).max() <= lipschitz * 1.0001 + 1e-5
    assert np.isfinite(fill).all()


def test_global_fill_robust_path_agrees_with_fast_path(monkeypatch: pytest.MonkeyPatch) -> None:
    shape = (64, 90)
    pts = _random_points(np.random.default_rng(7), 40, shape, integer=True)
    fast = global_fill(pts, shape)
    _force_path(monkeypatch, "vectorized")
    monkeypatch.setattr(raster, "_render", lambda *args: None)
    slow = global_fill(pts, shape)
    np.testing.assert_allclose(slow, fast, atol=1e-5)


def test_global_fill_in_many_row_blocks_matches_linearnd(monkeypatch: pytest.MonkeyPatch) -> None:
    shape = (70, 90)
    _force_path(monkeypatch, "vectorized")
    monkeypatch.setattr(raster, "_BLOCK_PIXELS", 500)  # 5 rows per block, 14 blocks
    pts = _random_points(np.random.default_rng(9), 50, shape, integer=False)
    ref = LinearNDInterpolator(pts[:, :2], pts[:, 2])(*_grid(shape))
    inside = np.isfinite(ref)
    assert np.abs(global_fill(pts, shape)[inside] - ref[inside]).max() < 1e-4


def test_label_map_tiles_the_grid_with_triangles_and_outside_regions() -> None:
    shape = (40, 50)
    pts = _random_points(np.random.default_rng(8), 20, shape, integer=True)
    pts[:, :2] = pts[:, :2] * 0.5 + [12, 10]
    tri = Delaunay(pts[:, :2])
    cycle = raster._hull_cycle(tri)
    polys, _ = raster._outside_polygons(tri.points, pts[:, 2], cycle, 1e5)
    quads = np.concatenate([tri.points[tri.simplices], tri.points[tri.simplices][:, 2:3]], 1)
    lab = raster.label_map(np.concatenate([quads, polys]), shape)
    assert (lab >= 0).all()  # every pixel owned by exactly one polygon
    inside = tri.find_simplex(np.stack(_grid(shape), -1).reshape(-1, 2)).reshape(shape) >= 0
    assert (lab[inside] < len(tri.simplices)).mean() > 0.97  # hull-edge pixels may go outside


def test_global_fill_degenerate_inputs() -> None:
    shape = (10, 12)
    one = global_fill(np.array([[3, 4, 2.5]]), shape)
    np.testing.assert_array_equal(one, np.full(shape, 2.5, np.float32))
    line = global_fill(np.array([[0, 5, 0.0], [10, 5, 10.0], [5, 5, 5.0]]), shape)
    np.testing.assert_allclose(line[0], np.minimum(np.arange(12), 10), atol=1e-5)
    np.testing.assert_array_equal(line[0], line[9])  # constant across the line
    dup = global_fill(np.array([[3, 4, 1.0], [3, 4, 1.0]]), shape)
    assert np.all(dup == 1.0)


def test_global_fill_points_outside_image_and_tiny_images() -> None:
    pts = np.array([[-5, -5, 0.0], [20, -5, 1.0], [-5, 20, 2.0]])
    assert np.isfinite(global_fill(pts, (1, 1))).all()
    wide = global_fill(pts, (3, 200))
    assert wide.shape == (3, 200) and np.isfinite(wide).all()


def test_global_fill_ignores_non_finite_rows_and_needs_one_point() -> None:
    pts = np.array([[0, 0, 1.0], [9, 0, 1.0], [0, 9, 1.0], [np.nan, 1, 1]])
    assert np.all(global_fill(pts, (10, 10)) == 1.0)
    with pytest.raises(InvalidInput, match="need at least one finite contact"):
        global_fill(np.array([[np.nan, 1, 1.0]]), (10, 10))
