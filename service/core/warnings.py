"""Warnings about likely rig-user mistakes in a request that is valid (the map is still sent).

A warning is a stable ``code`` (clients may switch on it) and a ``message`` for a person. The
rules, on validated contacts (x = column, y = row in pixels) in an (H, W) frame:

- ``contacts_look_like_um``: every contact lies in the top-left ``s·(W-1) × s·(H-1)`` pixels
  (2 % and 1 px of slack), where s is the pixel size used (µm per pixel). Contacts measured in µm
  and sent as pixels look exactly like this (x_um = s · x_px). Checked only when s ≤ 0.5, so that
  the corner is at most a quarter of the frame and contacts spread over the frame never match;
  coarser objectives (10×, 0.586 µm/px) are caught by the next rule only if very clustered.
- ``contacts_clustered``: the contacts' bounding box, in whole pixels, covers less than 5 % of the
  frame area: the map outside it is extrapolated. Not reported together with the rule above,
  which already names the cause.
- ``pixel_size_default``: the request named no ``pixel_size_um``; the model's (or the server's)
  default was used, both for resampling to the network's scale and for the answer's calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CLUSTER_AREA_FRACTION = 0.05  # bounding box / frame area below which contacts count as clustered
UM_CORNER_MAX_SCALE = 0.5  # the µm-as-pixels rule runs for pixel sizes up to this (µm per pixel)
UM_CORNER_SLACK = (1.02, 1.0)  # (factor, pixels) added to the corner's sides


@dataclass(frozen=True)
class RequestWarning:
    """One warning about a request: ``code`` (stable, snake_case) and ``message`` (for people)."""

    code: str
    message: str


def look_like_um(points: np.ndarray, shape: tuple[int, int], pixel_size_um: float) -> bool:
    """Whether every contact lies in the corner µm coordinates sent as pixels would fill.

    points: (N, 3) float, x px, y px, height µm; shape: (H, W) pixels; pixel_size_um: µm/px.
    """
    if points.shape[0] == 0 or not 0 < pixel_size_um <= UM_CORNER_MAX_SCALE:
        return False
    h, w = shape
    factor, pad = UM_CORNER_SLACK
    limit_x = pixel_size_um * (w - 1) * factor + pad
    limit_y = pixel_size_um * (h - 1) * factor + pad
    return bool(points[:, 0].max() <= limit_x and points[:, 1].max() <= limit_y)


def box_fraction(points: np.ndarray, shape: tuple[int, int]) -> float:
    """Area of the contacts' bounding box in whole pixels over the frame's, in [0, 1].

    points: (N, 3) float, x px, y px, height µm; shape: (H, W) pixels.
    """
    if points.shape[0] == 0:
        return 0.0
    span = np.ptp(points[:, :2], axis=0) + 1.0
    h, w = shape
    return float(min(1.0, span[0] * span[1] / (h * w)))


def contact_warnings(
    points: np.ndarray, shape: tuple[int, int], pixel_size_um: float
) -> list[RequestWarning]:
    """The contact-placement warnings (module doc) of validated (N, 3) contacts in (H, W)."""
    h, w = shape
    if look_like_um(points, shape, pixel_size_um):
        corner = f"{pixel_size_um * w:.0f}x{pixel_size_um * h:.0f}"
        return [
            RequestWarning(
                "contacts_look_like_um",
                f"all {points.shape[0]} contacts lie in the top-left {corner} px of the "
                f"{w}x{h} px frame, as contacts in µm sent as pixels would at "
                f"{pixel_size_um:g} µm/px: x and y must be pixels (x_px = x_um / pixel_size_um)",
            )
        ]
    fraction = box_fraction(points, shape)
    if fraction < CLUSTER_AREA_FRACTION:
        return [
            RequestWarning(
                "contacts_clustered",
                f"the contacts' bounding box covers {100 * fraction:.1f} % of the frame "
                f"(< {100 * CLUSTER_AREA_FRACTION:g} %): the map outside it is extrapolated",
            )
        ]
    return []


def pixel_size_warning(given: bool, used_um: float) -> list[RequestWarning]:
    """``pixel_size_default`` when the request named no pixel size (``given`` False)."""
    if given:
        return []
    return [
        RequestWarning(
            "pixel_size_default",
            f"pixel_size_um not given: the default {used_um:g} µm/px was used (network scale and "
            "the answer's calibration); send your objective's pixel size",
        )
    ]


def request_warnings(
    points: np.ndarray, shape: tuple[int, int], pixel_size_um: float, pixel_size_given: bool
) -> list[RequestWarning]:
    """Every warning (module doc) of one request, in a fixed order: contacts, then pixel size.

    points: validated (N, 3) float, x px, y px, height µm; shape: (H, W) of the image;
    pixel_size_um: the pixel size used (µm per pixel); pixel_size_given: the request named it.
    """
    return contact_warnings(points, shape, pixel_size_um) + pixel_size_warning(
        pixel_size_given, pixel_size_um
    )
