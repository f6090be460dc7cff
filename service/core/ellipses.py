"""One ellipse per segmented cell (``cv2.fitEllipse``) and its five sampling points.

Shared by the ``ellipse`` baseline (Liu et al.'s five-point ellipse fitting) and the
``ellipse5`` planner. Pixels: x = column, y = row, origin top-left.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage as ndi


@dataclass(frozen=True)
class Ellipse:
    """An ellipse fitted to one cell, in pixels. ``angle`` (radians) is the direction of
    semi-axis ``a`` measured from +x towards +y; ``b`` lies along angle + 90°."""

    label: int
    cx: float
    cy: float
    a: float
    b: float
    angle: float
    area_px: int

    def five_points(self) -> np.ndarray:
        """Centre and the 4 semi-axis midpoints, float64 (5,2) columns x, y."""
        ux, uy = np.cos(self.angle), np.sin(self.angle)
        du = np.array([ux, uy]) * self.a / 2.0
        dv = np.array([-uy, ux]) * self.b / 2.0
        c = np.array([self.cx, self.cy])
        return np.stack([c, c + du, c - du, c + dv, c - dv])

    def radius(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Normalized elliptical radius (1 on the ellipse) at pixels ``x``, ``y``; float32."""
        dx, dy = np.asarray(x, np.float32) - self.cx, np.asarray(y, np.float32) - self.cy
        ux, uy = np.float32(np.cos(self.angle)), np.float32(np.sin(self.angle))
        p = (dx * ux + dy * uy) / np.float32(max(self.a, 1e-3))
        q = (-dx * uy + dy * ux) / np.float32(max(self.b, 1e-3))
        return np.asarray(np.sqrt(p * p + q * q), np.float32)


def cell_ellipses(labels: np.ndarray) -> list[Ellipse]:
    """One ellipse per labelled cell (``cv2.fitEllipse`` on its outer contour), in label order.

    Cells whose contour has fewer than 5 points get a circle of equal area.
    """
    out: list[Ellipse] = []
    objects = ndi.find_objects(labels)
    for lab, sl in enumerate(objects, start=1):
        if sl is None:
            continue
        crop = (labels[sl] == lab).astype(np.uint8)
        area = int(crop.sum())
        contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contour = max(contours, key=len)
        oy, ox = sl[0].start, sl[1].start
        if len(contour) >= 5:
            (cx, cy), (w, h), ang = cv2.fitEllipse(contour)
            a, b, theta = w / 2.0, h / 2.0, np.deg2rad(ang)
        else:
            ys, xs = np.nonzero(crop)
            cx, cy, a, theta = xs.mean(), ys.mean(), np.sqrt(area / np.pi), 0.0
            b = a
        out.append(Ellipse(lab, float(cx + ox), float(cy + oy), float(a), float(b), theta, area))
    return out
