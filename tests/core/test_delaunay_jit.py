"""The compiled triangulation: qhull's triangles whenever it answers, None when unsure."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from service.core import raster
from service.core.augment import global_fill
from service.core.delaunay_jit import triangulate
from service.core.raster_jit import fill_triangulation


def _triangles(simplices: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(t) for t in np.sort(simplices, axis=1).tolist()}


@pytest.mark.parametrize("n", [3, 4, 10, 57, 300, 1000, 3000])
def test_same_triangles_as_qhull_for_points_in_general_position(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(5):
        xy = np.stack([rng.uniform(0, 639, n), rng.uniform(0, 479, n)], axis=1)
        found = triangulate(xy)
        assert found is not None  # float positions are never ambiguous in practice
        simplices, hull = found
        tri = Delaunay(xy)
        assert _triangles(simplices) == _triangles(tri.simplices)
        # hull: the same vertices in the same cyclic counter-clockwise order as raster's
        ref = raster._hull_cycle(tri)
        start = int(np.flatnonzero(ref == hull[0])[0])
        np.testing.assert_array_equal(np.roll(ref, -start), hull)


def test_clustered_and_anisotropic_point_sets() -> None:
    rng = np.random.default_rng(1)
    centres = rng.uniform(50, 450, (12, 2))
    xy = np.concatenate([c + rng.normal(0, 4, (40, 2)) for c in centres])
    xy = xy * [1.0, 0.05]  # very flat cloud
    found = triangulate(xy)
    assert found is not None  # float positions: unique, so the compiled path must answer
    assert _triangles(found[0]) == _triangles(Delaunay(xy).simplices)


def test_declines_ambiguous_and_degenerate_input() -> None:
    gx, gy = np.meshgrid(np.arange(0, 100, 10.0), np.arange(0, 80, 10.0))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    assert triangulate(grid) is None  # every grid square is cocircular
    assert triangulate(np.array([[0.0, 0], [1, 1], [2, 2], [3, 3]])) is None  # colinear
    assert triangulate(np.array([[0.0, 0], [1, 0]])) is None  # too few
    dup = np.array([[0.0, 0], [10, 0], [0, 10], [3, 3], [3, 3]])
    assert triangulate(dup) is None  # a duplicate is skipped: qhull decides


def test_scanline_declines_when_a_wedge_cannot_cover_the_frame() -> None:
    # three almost colinear points: the hull turns by ~180 degrees at both ends, so the
    # corner wedges (finite rhombi) leave pixels unclaimed; global_fill must still be exact
    xy = np.array([[10.0, 30.0], [60.0, 30.001], [110.0, 30.0]])
    z = np.array([1.0, 2.0, 3.0])
    found = triangulate(xy)
    assert found is not None
    shape = (60, 120)
    assert fill_triangulation(xy, z, found[0], found[1], shape) is None
    fill = global_fill(np.column_stack([xy, z]), shape)
    assert np.isfinite(fill).all()
    assert fill[5, 0] == pytest.approx(1.0, abs=1e-4)  # beyond the left end: its height
    assert fill[50, 119] == pytest.approx(3.0, abs=1e-4)
    assert fill[0, 60] == pytest.approx(2.0, abs=1e-3)  # across the middle: the middle's


def test_certainty_check_rejects_a_non_delaunay_diagonal() -> None:
    from service.core.delaunay_jit import _certain

    xy = np.array([[0.0, 0.0], [0.0, 9.0], [11.0, 10.0], [10.0, 0.0]])  # a, b, c, d
    x, y = xy[:, 0].copy(), xy[:, 1].copy()
    diag_ac = (np.array([0, 1, 2, 0, 2, 3]), np.array([-1, -1, 3, 2, -1, -1]))
    diag_bd = (np.array([0, 1, 3, 1, 2, 3]), np.array([-1, 5, -1, -1, -1, 1]))
    verdict = {name: _certain(x, y, t, h) for name, (t, h) in (("ac", diag_ac), ("bd", diag_bd))}
    assert sorted(verdict.values()) == [False, True]
    qhull = _triangles(Delaunay(xy).simplices)
    good = diag_ac if verdict["ac"] else diag_bd
    assert _triangles(good[0].reshape(-1, 3)) == qhull
