"""Compiled 2-D Delaunay triangulation (sweep-hull with edge flips), for the fast global fill.

A radial sweep after Sinclair's S-hull, in the half-edge form popularized by the Delaunator
library (our own implementation, compiled with numba): points are inserted in order of
distance from a seed triangle's circumcentre, each one joined to the hull edges it sees,
and every new edge is legalized by Lawson flips. It is faster than qhull (through scipy) for
the contact counts celldepth sees, which matters because global_fill runs on every request:
benchmarks/bench_global_fill.py times the two (docs/performance.md, "Global fill").

The result is only used when it is *certainly* a Delaunay triangulation of all the points,
so that the fill matches ``scipy.interpolate.LinearNDInterpolator``: :func:`triangulate`
returns None (the caller then uses scipy's qhull) whenever a point was skipped (duplicate
or exactly on the growing hull), a triangle is degenerate, the triangle count disagrees
with Euler's formula, or two adjacent triangles are cocircular to within rounding.

Exact ties. Four or more exactly cocircular points (common when contacts sit on integer
pixels: a rectangle of four contacts is one) have several Delaunay triangulations, and
LinearNDInterpolator's choice among them is qhull's processing order: it changes when the
same contacts are listed in another order. When every coordinate is an integer and they
span at most :data:`EXACT_RANGE` pixels, every predicate here is computed exactly in
float64, and ties are broken by symbolic perturbation instead: each point's lift
``x² + y²`` is raised by ``ε^rank`` (rank = its place in (x, y) lexicographic order,
ε → 0). That makes the triangulation unique and independent of the input order; on a
cocircular quadrilateral it keeps the diagonal that does not touch the lexicographically
first corner. The result is still a Delaunay triangulation (no point strictly inside any
circumcircle); inside tied quadrilaterals it may take the other diagonal than qhull did.
"""

from __future__ import annotations

import math

import numpy as np

from celldepth.core.jit import njit

_STACK = 1024  # pending edges in one legalization (flip chains are short in practice)
_COCIRCULAR_REL = 1e-9  # incircle below this fraction of its magnitude bound: not certain
EXACT_RANGE = 4096.0  # integer coordinates spanning at most this: incircle (|.| <= 12·D^4 <
# 3.4e15 < 2^53, D the span) and orientation are computed exactly in float64


@njit
def _cross(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    """Twice the signed area of (a, b, c); > 0 when c is left of a->b (x right, y up)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit
def _incircle(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, px: float, py: float
) -> tuple[float, float]:
    """(determinant, magnitude bound) of the incircle test of p against (a, b, c)."""
    dx, dy = ax - px, ay - py
    ex, ey = bx - px, by - py
    fx, fy = cx - px, cy - py
    ap, bp, cp = dx * dx + dy * dy, ex * ex + ey * ey, fx * fx + fy * fy
    det = dx * (ey * cp - bp * fy) - dy * (ex * cp - bp * fx) + ap * (ex * fy - ey * fx)
    bound = (
        abs(dx) * (abs(ey * cp) + abs(bp * fy))
        + abs(dy) * (abs(ex * cp) + abs(bp * fx))
        + ap * (abs(ex * fy) + abs(ey * fx))
    )
    return det, bound


@njit
def _before(x: np.ndarray, y: np.ndarray, i: int, j: int) -> bool:
    """Point i precedes point j in (x, y) lexicographic order."""
    return x[i] < x[j] or (x[i] == x[j] and y[i] < y[j])


@njit
def _tie_flips(x: np.ndarray, y: np.ndarray, p0: int, pr: int, pl: int, p1: int) -> bool:
    """For exactly cocircular (p0, pr, pl, p1) with diagonal pr-pl: True when the perturbed
    predicate wants the other diagonal p0-p1, i.e. the lexicographically first of the four
    (the most raised lift) is an end of pr-pl."""
    first = p0
    for q in (pr, pl, p1):
        if _before(x, y, q, first):
            first = q
    return first in (pr, pl)


@njit
def _circum(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float
) -> tuple[float, float, float]:
    """Circumcentre (x, y) and squared radius of (a, b, c); radius inf when colinear."""
    dx, dy = bx - ax, by - ay
    ex, ey = cx - ax, cy - ay
    bl, cl = dx * dx + dy * dy, ex * ex + ey * ey
    den = dx * ey - dy * ex
    if den == 0.0:
        return 0.0, 0.0, np.inf
    d = 0.5 / den
    ox, oy = (ey * bl - dy * cl) * d, (dx * cl - ex * bl) * d
    return ax + ox, ay + oy, ox * ox + oy * oy


@njit
def _pseudo_angle(dx: float, dy: float) -> float:
    """Monotone in the angle of (dx, dy), in [0, 1]."""
    s = abs(dx) + abs(dy)
    p = dx / s if s > 0 else 0.0
    return (3.0 - p if dy > 0 else 1.0 + p) / 4.0


@njit
def _hash_key(x: float, y: float, cx: float, cy: float, size: int) -> int:
    return math.floor(_pseudo_angle(x - cx, y - cy) * size) % size


@njit
def _link(half: np.ndarray, a: int, b: int) -> None:
    half[a] = b
    if b != -1:
        half[b] = a


@njit
def _add_triangle(
    tri: np.ndarray, half: np.ndarray, t: int, i0: int, i1: int, i2: int, a: int, b: int, c: int
) -> int:
    tri[t], tri[t + 1], tri[t + 2] = i0, i1, i2
    _link(half, t, a)
    _link(half, t + 1, b)
    _link(half, t + 2, c)
    return t


@njit
def _legalize(
    a: int,
    x: np.ndarray,
    y: np.ndarray,
    tri: np.ndarray,
    half: np.ndarray,
    hull_tri: np.ndarray,
    hull_prev: np.ndarray,
    hull_start: int,
    stack: np.ndarray,
) -> int:
    """Flip edges from half-edge ``a`` until locally Delaunay; returns the edge opposite the
    new point in its last triangle (as Delaunator's legalize). Exact ties stay as built;
    :func:`_resolve_ties` settles them afterwards (keeping this hot loop lean)."""
    i = 0
    ar = 0
    while True:
        b = half[a]
        a0 = a - a % 3
        ar = a0 + (a + 2) % 3
        if b == -1:
            if i == 0:
                break
            i -= 1
            a = stack[i]
            continue
        b0 = b - b % 3
        al = a0 + (a + 1) % 3
        bl = b0 + (b + 2) % 3
        p0, pr, pl, p1 = tri[ar], tri[a], tri[al], tri[bl]
        det, _ = _incircle(x[p0], y[p0], x[pr], y[pr], x[pl], y[pl], x[p1], y[p1])
        if det < 0.0:
            if half[bl] == -1:  # the flipped edge was on the hull: fix the hull's triangle ref
                e = hull_start
                while True:
                    if hull_tri[e] == bl:
                        hull_tri[e] = a
                        break
                    e = hull_prev[e]
                    if e == hull_start:
                        break
            _flip(a, b, tri, half)
            br = b0 + (b + 1) % 3
            if i < stack.size:
                stack[i] = br
                i += 1
        else:
            if i == 0:
                break
            i -= 1
            a = stack[i]
    return ar


@njit
def _sweep(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Triangles (3T,) int64 vertex ids, half-edges (3T,), hull_next (n,), hull start, and
    the number of points skipped (T = 0 when no seed triangle exists)."""
    n = x.size
    empty = np.zeros(0, np.int64)
    cx = (x.min() + x.max()) / 2.0
    cy = (y.min() + y.max()) / 2.0
    i0 = int(np.argmin((x - cx) ** 2 + (y - cy) ** 2))
    d0 = (x - x[i0]) ** 2 + (y - y[i0]) ** 2
    d0[i0] = np.inf
    i1 = int(np.argmin(d0))
    if not d0[i1] > 0.0 or not np.isfinite(d0[i1]):
        return empty, empty, empty, 0, n
    i2, best = -1, np.inf
    for i in range(n):
        if i != i0 and i != i1:
            r = _circum(x[i0], y[i0], x[i1], y[i1], x[i], y[i])[2]
            if r < best:
                i2, best = i, r
    if i2 < 0 or not np.isfinite(best):
        return empty, empty, empty, 0, n
    if _cross(x[i0], y[i0], x[i1], y[i1], x[i2], y[i2]) > 0.0:
        i1, i2 = i2, i1  # triangles are kept clockwise (x right, y up)
    ccx, ccy, _ = _circum(x[i0], y[i0], x[i1], y[i1], x[i2], y[i2])
    ids = np.argsort((x - ccx) ** 2 + (y - ccy) ** 2, kind="mergesort")

    max_tri = max(2 * n - 5, 1)
    tri = np.full(3 * max_tri, -1, np.int64)
    half = np.full(3 * max_tri, -1, np.int64)
    hull_prev = np.zeros(n, np.int64)
    hull_next = np.zeros(n, np.int64)
    hull_tri = np.zeros(n, np.int64)
    size = max(math.ceil(math.sqrt(n)), 1)
    hull_hash = np.full(size, -1, np.int64)
    stack = np.zeros(_STACK, np.int64)

    hull_start = i0
    hull_next[i0] = i1
    hull_prev[i2] = i1
    hull_next[i1] = i2
    hull_prev[i0] = i2
    hull_next[i2] = i0
    hull_prev[i1] = i0
    hull_tri[i0], hull_tri[i1], hull_tri[i2] = 0, 1, 2
    hull_hash[_hash_key(x[i0], y[i0], ccx, ccy, size)] = i0
    hull_hash[_hash_key(x[i1], y[i1], ccx, ccy, size)] = i1
    hull_hash[_hash_key(x[i2], y[i2], ccx, ccy, size)] = i2
    t_len = 0
    _add_triangle(tri, half, t_len, i0, i1, i2, -1, -1, -1)
    t_len += 3
    skipped = 0
    for k in range(n):
        i = ids[k]
        if i in (i0, i1, i2):
            continue
        px, py = x[i], y[i]
        key = _hash_key(px, py, ccx, ccy, size)
        start = 0
        for j in range(size):
            start = hull_hash[(key + j) % size]
            if start != -1 and start != hull_next[start]:
                break
        start = hull_prev[start]
        e = start
        while True:  # find a hull edge e -> next that the point sees
            q = hull_next[e]
            if _cross(px, py, x[e], y[e], x[q], y[q]) > 0.0:
                break
            e = q
            if e == start:
                e = -1
                break
        if e == -1:  # duplicate, or exactly on the hull: qhull will decide instead
            skipped += 1
            continue
        t = _add_triangle(tri, half, t_len, e, i, hull_next[e], -1, -1, hull_tri[e])
        t_len += 3
        hull_tri[i] = _legalize(t + 2, x, y, tri, half, hull_tri, hull_prev, hull_start, stack)
        hull_tri[e] = t
        nn = hull_next[e]
        while True:  # walk forward, adding triangles while the point sees the edge
            q = hull_next[nn]
            if not _cross(px, py, x[nn], y[nn], x[q], y[q]) > 0.0:
                break
            t = _add_triangle(tri, half, t_len, nn, i, q, hull_tri[i], -1, hull_tri[nn])
            t_len += 3
            hull_tri[i] = _legalize(t + 2, x, y, tri, half, hull_tri, hull_prev, hull_start, stack)
            hull_next[nn] = nn  # removed from the hull
            nn = q
        if e == start:  # walk backward from the other side
            while True:
                q = hull_prev[e]
                if not _cross(px, py, x[q], y[q], x[e], y[e]) > 0.0:
                    break
                t = _add_triangle(tri, half, t_len, q, i, e, -1, hull_tri[e], hull_tri[q])
                t_len += 3
                _legalize(t + 2, x, y, tri, half, hull_tri, hull_prev, hull_start, stack)
                hull_tri[q] = t
                hull_next[e] = e
                e = q
        hull_start = e
        hull_prev[i] = e
        hull_next[e] = i
        hull_prev[nn] = i
        hull_next[i] = nn
        hull_hash[_hash_key(px, py, ccx, ccy, size)] = i
        hull_hash[_hash_key(x[e], y[e], ccx, ccy, size)] = e
    return tri[:t_len], half[:t_len], hull_next, hull_start, skipped


@njit
def _edge_incircle(
    e: int, o: int, x: np.ndarray, y: np.ndarray, tri: np.ndarray
) -> tuple[int, int, int, int, float, float]:
    """Interior edge of half-edges e and o = half[e]: (p0, pr, pl, p1) — e's opposite vertex,
    e's start and end, o's opposite vertex — and the incircle (det, bound) of p1 against
    (p0, pr, pl); det > 0 means locally Delaunay."""
    e0 = e - e % 3
    p0, pr, pl = tri[e0 + (e + 2) % 3], tri[e], tri[e0 + (e + 1) % 3]
    p1 = tri[o - o % 3 + (o + 2) % 3]
    det, bound = _incircle(x[p0], y[p0], x[pr], y[pr], x[pl], y[pl], x[p1], y[p1])
    return p0, pr, pl, p1, det, bound


@njit
def _flip(a: int, b: int, tri: np.ndarray, half: np.ndarray) -> None:
    """Flip the edge shared by half-edges ``a`` and ``b`` (= half[a]) in place."""
    a0, b0 = a - a % 3, b - b % 3
    ar = a0 + (a + 2) % 3
    bl = b0 + (b + 2) % 3
    p0, p1 = tri[ar], tri[bl]
    tri[a] = p1
    tri[b] = p0
    hbl = half[bl]
    _link(half, a, hbl)
    _link(half, b, half[ar])
    _link(half, ar, bl)


@njit
def _resolve_ties(x: np.ndarray, y: np.ndarray, tri: np.ndarray, half: np.ndarray) -> bool:
    """Flip exactly cocircular edges the perturbed predicate rejects (:func:`_tie_flips`)
    until none is left: Lawson's algorithm for the perturbed lift, which terminates at its
    unique triangulation. A tie flip keeps every triangle's circumcircle, so it never makes
    an edge illegal. Returns False if the pass bound is hit (the caller declines)."""
    for _ in range(tri.size + 1):
        flipped = False
        for e in range(tri.size):
            o = half[e]
            if o < e:
                continue
            p0, pr, pl, p1, det, _ = _edge_incircle(e, o, x, y, tri)
            if det == 0.0 and _tie_flips(x, y, p0, pr, pl, p1):
                _flip(e, o, tri, half)
                flipped = True
        if not flipped:
            return True
    return False


@njit
def _certain(x: np.ndarray, y: np.ndarray, tri: np.ndarray, half: np.ndarray, exact: bool) -> bool:
    """True when every triangle is non-degenerate and every interior edge is strictly locally
    Delaunay (not cocircular to within rounding; with ``exact`` predicates, an exact tie
    resolved as :func:`_tie_flips` says): then the triangulation is *the* Delaunay
    triangulation (of the perturbed lift, for ties), whatever happened while it was built."""
    for t in range(0, tri.size, 3):
        a, b, c = tri[t], tri[t + 1], tri[t + 2]
        if not _cross(x[a], y[a], x[b], y[b], x[c], y[c]) < 0.0:
            return False
    for e in range(tri.size):
        o = half[e]
        if o < e:  # hull edge (-1) or pair already checked
            continue
        p0, pr, pl, p1, det, bound = _edge_incircle(e, o, x, y, tri)
        if exact and det == 0.0:
            if _tie_flips(x, y, p0, pr, pl, p1):
                return False
        elif det <= _COCIRCULAR_REL * bound:  # illegal (det < 0) or ambiguous
            return False
    return True


def exact_predicates(x: np.ndarray, y: np.ndarray) -> bool:
    """True when every coordinate is an integer and x and y each span at most
    :data:`EXACT_RANGE` (then orientation and incircle tests are exact in float64 and exact
    ties can be broken)."""
    if x.size == 0 or np.ptp(x) > EXACT_RANGE or np.ptp(y) > EXACT_RANGE:
        return False
    return bool(np.all(x == np.rint(x)) and np.all(y == np.rint(y)))


def triangulate(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Delaunay triangulation of (N, 2) float64 points -> (simplices (T, 3) int64, hull (M,)
    int64 counter-clockwise for x right / y up), or None when it is not certainly Delaunay and
    complete (see the module docstring: the caller falls back to qhull). Exact ties on integer
    coordinates are broken by symbolic perturbation (module docstring)."""
    x = np.ascontiguousarray(xy[:, 0], dtype=np.float64)
    y = np.ascontiguousarray(xy[:, 1], dtype=np.float64)
    if x.size < 3:
        return None
    exact = exact_predicates(x, y)
    tri, half, hull_next, start, skipped = _sweep(x, y)
    if skipped or tri.size == 0:
        return None
    hull = [start]
    e = int(hull_next[start])
    while e != start and len(hull) <= x.size:
        hull.append(e)
        e = int(hull_next[e])
    if e != start or tri.size // 3 != 2 * x.size - 2 - len(hull):
        return None
    if exact and not _resolve_ties(x, y, tri, half):
        return None
    if not _certain(x, y, tri, half, exact):
        return None
    return tri.reshape(-1, 3), np.asarray(hull[::-1], dtype=np.int64)


@njit
def _incircles(
    x: np.ndarray, y: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
) -> np.ndarray:
    """Incircle determinants of points d[k] against triangles (a[k], b[k], c[k])."""
    out = np.empty(a.size)
    for k in range(a.size):
        p, q, r, s = a[k], b[k], c[k], d[k]
        out[k] = _incircle(x[p], y[p], x[q], y[q], x[r], y[r], x[s], y[s])[0]
    return out


def tied_triangles(xy: np.ndarray, simplices: np.ndarray) -> np.ndarray:
    """(T,) bool: triangles sharing an edge with an exactly cocircular neighbour, for integer
    coordinates (:func:`exact_predicates`; all False otherwise). Their union is where two
    Delaunay triangulations of the points may differ (any triangulation of a cocircular
    polygon covers the same pixels), i.e. where the fill may differ from LinearND's."""
    t = np.asarray(simplices, dtype=np.int64).reshape(-1, 3)
    tied = np.zeros(len(t), dtype=bool)
    x = np.ascontiguousarray(xy[:, 0], dtype=np.float64)
    y = np.ascontiguousarray(xy[:, 1], dtype=np.float64)
    if len(t) < 2 or not exact_predicates(x, y):
        return tied
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    opposite = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    owner = np.tile(np.arange(len(t)), 3)
    key = np.sort(edges, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    k = key[order]
    pair = np.flatnonzero((k[1:] == k[:-1]).all(axis=1))  # interior edges: two owners
    i, j = order[pair], order[pair + 1]
    det = _incircles(x, y, opposite[i], key[i, 0], key[i, 1], opposite[j])
    zero = det == 0
    tied[owner[i[zero]]] = True
    tied[owner[j[zero]]] = True
    return tied
