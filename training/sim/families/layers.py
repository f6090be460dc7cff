"""Cells drawn one by one onto a canvas, side by side or piled up.

:class:`Layers` keeps the canvas maps (height, labels, Σ Δn·h, granule density, nuclei)
while a family adds cells as height patches over windows. Two layering rules: ``"max"``,
the upper envelope (cells side by side; a pixel belongs to the taller), and ``"sum"``, a
cell lying on what is there (heights and optical paths add; the new cell labels the pixels
it covers).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from celldepth.training.sim.families.base import Geometry
from celldepth.training.sim.families.optical import finish_opl

LAYERING = ("max", "sum")


class Layers:
    """Canvas maps of ``n`` cells (labels 1..n) on a ``shape`` (H, W) canvas.

    Δn per label is drawn in ``dn_range`` (float32 (n+1,)); inside nuclei it is 10–25 %
    lower (one factor per scene).
    """

    def __init__(
        self,
        shape: tuple[int, int],
        n: int,
        dn_range: tuple[float, float],
        rng: np.random.Generator,
    ) -> None:
        self.height = np.zeros(shape, np.float32)
        self.labels = np.zeros(shape, np.int32)
        self.opl = np.zeros(shape, np.float32)
        self.weight = np.full(shape, 0.08, np.float32)
        self.nucleus = np.zeros(shape, bool)
        self.dn = np.zeros(n + 1, np.float32)
        self.dn[1:] = rng.uniform(*dn_range, n)
        self.nuc_drop = float(rng.uniform(0.1, 0.25))
        self.rows: list[list[float]] = []

    def add(
        self,
        label: int,
        patch: np.ndarray,
        win: tuple[slice, slice],
        mode: str,
        q: np.ndarray | None = None,
        nucleus: tuple[float, float, float, float, float] | None = None,
    ) -> np.ndarray:
        """Add cell ``label``'s height ``patch`` (µm, float32 over canvas window ``win``).

        ``q`` (float over ``win``): normalized elliptic radius to its nucleus (< 1 inside),
        ``nucleus`` its (cx, cy px, a, b µm, θ) for nucleoli. Returns the bool mask (over
        ``win``) of the pixels the cell now labels.
        """
        h, lab, opl = self.height[win], self.labels[win], self.opl[win]
        inside = patch > 0
        nuc_soft = 0.0 if q is None else np.clip((1.15 - q) / 0.3, 0.0, 1.0)
        contrib = (self.dn[label] * (1.0 - nuc_soft * self.nuc_drop) * patch).astype(np.float32)
        if mode == "sum":
            h[inside] += patch[inside]
            opl[inside] += contrib[inside]
            own = inside
        else:
            own = inside & (patch > h)
            h[own] = patch[own]
            opl[own] = contrib[own]
        lab[own] = label
        if q is not None:
            near = (0.08 + 0.12 * np.exp(-np.maximum(q - 1.0, 0.0) * 1.5)).astype(np.float32)
            self.weight[win][own] = near[own]
            self.nucleus[win] |= (q < 1.0) & inside
        if nucleus is not None:
            self.rows.append([label, *nucleus])
        return own

    def geometry(
        self,
        centres: np.ndarray,
        kinds: list[str],
        px: float,
        rng: np.random.Generator,
        params: dict[str, Any],
        nucleoli_count: tuple[int, int] = (2, 6),
    ) -> Geometry:
        """The finished :class:`Geometry` (texture, nucleoli and granules added)."""
        nuclei = np.asarray(self.rows, np.float64).reshape(-1, 6)
        opl, absorb = finish_opl(
            self.opl, self.labels, nuclei, self.weight, self.dn, px, rng, nucleoli_count
        )
        return Geometry(
            height=self.height,
            labels=self.labels,
            opl=opl,
            absorb=absorb,
            nucleus=self.nucleus & (self.labels > 0),
            centres=np.asarray(centres, np.float64).reshape(-1, 2),
            kinds=kinds,
            params=params,
        )
