"""What every scene family receives and returns, and geometry helpers they share.

A family turns a :class:`Canvas` (the padded frame, pixel size, density) and a numpy
Generator into a :class:`Geometry`: the true height map, a cell/substrate label map and the
optical path excess the renderer images. Labels follow one convention: 0 = substrate,
``k`` = the cell whose centre is ``centres[k - 1]`` and whose kind is ``kinds[k - 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np


@dataclass(frozen=True)
class Canvas:
    """Where a family draws: a ``shape`` (H, W) px canvas whose central ``frame`` (h, w)
    starts ``margin`` px from the top-left corner; ``px`` µm/pixel; ``confluence`` the cell
    density relative to a confluent monolayer of the family; ``dn_cytoplasm`` the range of
    the cytoplasm's refractive-index excess over the medium; ``spread_area_um2`` overrides
    the family's spread-cell area range (µm²) where the family has one."""

    shape: tuple[int, int]
    frame: tuple[int, int]
    margin: int
    px: float
    confluence: float
    mitotic_fraction: float = 0.04
    dn_cytoplasm: tuple[float, float] = (0.02, 0.04)
    spread_area_um2: tuple[float, float] | None = None

    def frame_box(self) -> tuple[int, int, int, int]:
        """The frame as (x0, y0, x1, y1) canvas px."""
        m = self.margin
        return (m, m, m + self.frame[1], m + self.frame[0])


@dataclass
class Geometry:
    """One family's scene on the canvas.

    ``height`` float32 (H, W) µm, exactly 0 on substrate; ``labels`` int32 (H, W);
    ``opl`` float32 (H, W) µm, optical path excess Σ(n − n_medium)·dz of cells (nuclei,
    nucleoli, granules included); ``absorb`` float32 (H, W) absorbance (weak amplitude);
    ``nucleus`` bool (H, W); ``centres`` float64 (n, 2) x, y canvas px per label;
    ``kinds`` (n,) a word per label ("spread", "rounded", "soma", ...); ``params`` what the
    family drew (JSON-ready scalars).
    """

    height: np.ndarray
    labels: np.ndarray
    opl: np.ndarray
    absorb: np.ndarray
    nucleus: np.ndarray
    centres: np.ndarray
    kinds: list[str]
    params: dict[str, Any] = field(default_factory=dict)


def edge_distances(labels: np.ndarray, px: float) -> tuple[np.ndarray, np.ndarray]:
    """Distances (µm, float32 (H, W)) from each cell pixel to free substrate and to a neighbour.

    A neighbour border is a cell pixel 4-adjacent to a pixel of another cell.
    """
    lab = np.pad(labels, 1, mode="edge")
    centre = lab[1:-1, 1:-1]
    border = np.zeros(labels.shape, bool)
    for nb in (lab[:-2, 1:-1], lab[2:, 1:-1], lab[1:-1, :-2], lab[1:-1, 2:]):
        border |= (nb != centre) & (nb > 0) & (centre > 0)
    d_sub = cv2.distanceTransform((labels > 0).astype(np.uint8), cv2.DIST_L2, 5)
    d_nb = cv2.distanceTransform((~border).astype(np.uint8), cv2.DIST_L2, 5)
    return d_sub * np.float32(px), d_nb * np.float32(px)


def per_cell(n: int, rng: np.random.Generator, lo: float, hi: float) -> np.ndarray:
    """float32 (n+1,) lookup table indexed by label, uniform in [lo, hi], entry 0 unused."""
    out = np.zeros(n + 1, np.float32)
    out[1:] = rng.uniform(lo, hi, n)
    return out


def window(
    shape: tuple[int, int], cx: float, cy: float, reach: float
) -> tuple[slice, slice] | None:
    """Canvas window (rows, cols) of ±``reach`` px around (``cx``, ``cy``), None if empty."""
    h, w = shape
    x0, x1 = max(0, int(cx - reach)), min(w, int(cx + reach) + 1)
    y0, y1 = max(0, int(cy - reach)), min(h, int(cy + reach) + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    return (slice(y0, y1), slice(x0, x1))


def ellipse_q(
    win: tuple[slice, slice], cx: float, cy: float, a: float, b: float, theta: float, px: float
) -> np.ndarray:
    """Normalized elliptic radius (float64 over ``win``) of an ellipse: centre px, semi-axes µm."""
    dx = (np.arange(win[1].start, win[1].stop)[None, :] - cx) * px
    dy = (np.arange(win[0].start, win[0].stop)[:, None] - cy) * px
    c, s = np.cos(theta), np.sin(theta)
    return np.sqrt(((c * dx + s * dy) / a) ** 2 + ((-s * dx + c * dy) / b) ** 2)


def cap_profile(q: np.ndarray, power: float = 0.5) -> np.ndarray:
    """Height fraction of a cap at normalized radius ``q``: (1 − q²)^power, 0 outside."""
    return np.clip(1.0 - q * q, 0.0, 1.0) ** power


def cap_patch(
    win: tuple[slice, slice],
    ellipse: tuple[float, float, float, float, float],
    px: float,
    peak: float,
    power: float = 0.5,
) -> np.ndarray:
    """Height (µm, float32 over ``win``) of a cap ``peak``·(1 − q²)^power on ``ellipse``
    (cx, cy px, semi-axes a, b µm, θ rad; see :func:`ellipse_q`, :func:`cap_profile`)."""
    q = ellipse_q(win, *ellipse, px)
    return (peak * cap_profile(q, power)).astype(np.float32)


def count_rounded(kinds: list[str]) -> int:
    """Number of rounded (mitotic, dead or piled) cells among ``kinds``."""
    return sum(k == "rounded" for k in kinds)
