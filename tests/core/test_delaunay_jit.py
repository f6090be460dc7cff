"""The compiled triangulation: qhull's triangles whenever the Delaunay triangulation is unique,
an order-independent Delaunay triangulation on exact integer ties, None when unsure."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from celldepth.core import raster
from celldepth.core.augment import global_fill
from celldepth.core.delaunay_jit import exact_predicates, triangulate
from celldepth.core.raster_jit import fill_triangulation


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
    gx, gy = np.meshgrid(np.arange(0, 50, 5.5), np.arange(0, 40, 5.5))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    assert triangulate(grid) is None  # cocircular squares, inexact coordinates: qhull decides
    assert triangulate(np.array([[0.0, 0], [1, 1], [2, 2], [3, 3]])) is None  # colinear
    assert triangulate(np.array([[0.0, 0], [1, 0]])) is None  # too few
    dup = np.array([[0.0, 0], [10, 0], [0, 10], [3, 3], [3, 3]])
    assert triangulate(dup) is None  # a duplicate is skipped: qhull decides


def test_exact_predicates_need_integers_within_the_exact_span() -> None:
    assert exact_predicates(np.array([0.0, 639.0]), np.array([0.0, 479.0]))
    assert not exact_predicates(np.array([0.0, 639.5]), np.array([0.0, 479.0]))
    assert not exact_predicates(np.array([0.0, 5000.0]), np.array([0.0, 1.0]))


def _incircle_int(
    a: tuple[int, int], b: tuple[int, int], c: tuple[int, int], d: tuple[int, int]
) -> int:
    """Exact incircle determinant (Python ints): > 0 when d is inside circle(a, b, c), a b c ccw
    in (x right, y up) — sign flipped for clockwise input."""
    rows = [(p[0] - d[0], p[1] - d[1]) for p in (a, b, c)]
    m = [(x, y, x * x + y * y) for x, y in rows]
    det = (
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    )
    orient = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    return det if orient > 0 else -det


def _assert_delaunay(xy: np.ndarray, simplices: np.ndarray) -> None:
    """No input point strictly inside any triangle's circumcircle (exact, integer input)."""
    pts = [(int(x), int(y)) for x, y in xy]
    for t in simplices.tolist():
        a, b, c = (pts[i] for i in t)
        inside = [i for i, p in enumerate(pts) if i not in t and _incircle_int(a, b, c, p) > 0]
        assert not inside, (t, inside)


def test_integer_grid_ties_give_an_order_independent_delaunay_triangulation() -> None:
    gx, gy = np.meshgrid(np.arange(0, 100, 10.0), np.arange(0, 80, 10.0))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    found = triangulate(grid)
    assert found is not None  # every square is cocircular, but the ties are exact
    simplices, hull = found
    assert len(simplices) == 2 * 9 * 7
    _assert_delaunay(grid, simplices)
    assert len(hull) == 2 * (10 + 8) - 4  # colinear boundary points are hull vertices
    for seed in range(3):
        perm = np.random.default_rng(seed).permutation(len(grid))
        again = triangulate(grid[perm])
        assert again is not None
        assert _triangles(perm[again[0]]) == _triangles(simplices)


def test_random_integer_contacts_take_the_compiled_path_and_stay_delaunay() -> None:
    rng = np.random.default_rng(7)
    answered = 0
    for _ in range(5):
        xy = np.unique(np.stack([rng.integers(0, 640, 400), rng.integers(0, 480, 400)], 1), axis=0)
        xy = rng.permutation(xy).astype(np.float64)
        found = triangulate(xy)
        if found is None:
            continue
        answered += 1
        _assert_delaunay(xy, found[0])
        perm = rng.permutation(len(xy))
        again = triangulate(xy[perm])
        assert again is not None and _triangles(perm[again[0]]) == _triangles(found[0])
    assert answered >= 4


def test_a_cocircular_square_keeps_the_diagonal_away_from_its_first_corner() -> None:
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    for seed in range(4):
        perm = np.random.default_rng(seed).permutation(4)
        found = triangulate(square[perm])
        assert found is not None
        corners = {frozenset(perm[t].tolist()) for t in found[0]}
        # the diagonal 1-3 (not touching (0, 0), the lexicographically first corner)
        assert corners == {frozenset({0, 1, 3}), frozenset({1, 2, 3})}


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
    from celldepth.core.delaunay_jit import _certain

    xy = np.array([[0.0, 0.0], [0.0, 9.0], [11.0, 10.0], [10.0, 0.0]])  # a, b, c, d
    x, y = xy[:, 0].copy(), xy[:, 1].copy()
    diag_ac = (np.array([0, 1, 2, 0, 2, 3]), np.array([-1, -1, 3, 2, -1, -1]))
    diag_bd = (np.array([0, 1, 3, 1, 2, 3]), np.array([-1, 5, -1, -1, -1, 1]))
    verdict = {
        name: _certain(x, y, t, h, False) for name, (t, h) in (("ac", diag_ac), ("bd", diag_bd))
    }
    assert sorted(verdict.values()) == [False, True]
    qhull = _triangles(Delaunay(xy).simplices)
    good = diag_ac if verdict["ac"] else diag_bd
    assert _triangles(good[0].reshape(-1, 3)) == qhull


def test_tied_triangles_marks_cocircular_pairs_only() -> None:
    from celldepth.core.delaunay_jit import tied_triangles

    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [5.0, 30.0]])
    found = triangulate(square)
    assert found is not None
    tied = tied_triangles(square, found[0])
    in_square = np.array([4 not in t for t in found[0].tolist()])
    np.testing.assert_array_equal(tied, in_square)  # the square's two triangles, not the cap
    assert not tied_triangles(square + 0.25, found[0]).any()  # inexact: nothing claimed
    rng = np.random.default_rng(2)
    xy = np.stack([rng.uniform(0, 100, 200), rng.uniform(0, 80, 200)], 1).round()
    xy = np.unique(xy, axis=0)  # dense integer points: a few exact ties
    found = triangulate(xy)
    assert found is not None
    tied = tied_triangles(xy, found[0])
    assert 0 < tied.sum() < len(tied)
    pts = [(int(a), int(b)) for a, b in xy]
    for k, t in enumerate(found[0].tolist()):  # brute force: a 4th point on its circumcircle
        on_circle = any(
            _incircle_int(*(pts[v] for v in t), pts[q]) == 0 for q in range(len(pts)) if q not in t
        )
        assert tied[k] == on_circle, t
