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
- ``uncertainty_omitted`` (celldepth.core.uncertainty): the answer would be too large with σ.
- ``self_check_skipped`` (celldepth.engine_selfcheck): fewer contacts than the self-check needs
  (celldepth.core.selfcheck.MIN_CONTACTS); the answer is the method's map without held-out
  numbers (``method=auto``: the default method's), as with ``folds=0``.

A kind of warning whose ``doubts_input`` is true (:data:`KINDS`: only ``contacts_look_like_um``)
says the input is probably not what it claims to be. σ is calibrated on valid input and cannot
see such a mistake, so an answer with one carries no ``expected_mae_um`` (the engine drops it):
the σ of a map made from µm read as pixels claims a fraction of its true error. Nor does it
carry ``heldout_mae_um`` and the candidates' held-out errors: they measure the map against the
contacts as sent, which is not its error if they are misread (the self-check's status is then
``withheld``, naming the code). Clustered contacts (σ grows away from them), a default pixel
size (the model's own scale), an omitted σ and a skipped self-check do not doubt the input.

On binary REST answers, where there is no JSON ``warnings``, the header ``X-Warnings`` lists the
codes and ``X-Warning-Messages`` the warnings themselves (:func:`to_header`, :func:`from_header`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from urllib.parse import quote, unquote

import numpy as np

CLUSTER_AREA_FRACTION = 0.05  # bounding box / frame area below which contacts count as clustered
UM_CORNER_MAX_SCALE = 0.5  # the µm-as-pixels rule runs for pixel sizes up to this (µm per pixel)
UM_CORNER_SLACK = (1.02, 1.0)  # (factor, pixels) added to the corner's sides


HEADER_SAFE = "".join(chr(c) for c in range(0x20, 0x7F) if chr(c) not in "%,")
"""Characters a message keeps in X-Warning-Messages; all others are percent-encoded UTF-8."""


@dataclass(frozen=True)
class WarningKind:
    """A kind of warning: its ``code`` and whether it puts the input's validity in doubt
    (``doubts_input``: then the answer carries no expected MAE; module doc)."""

    code: str
    doubts_input: bool


KINDS: dict[str, WarningKind] = {
    kind.code: kind
    for kind in (
        WarningKind("contacts_look_like_um", doubts_input=True),
        WarningKind("contacts_clustered", doubts_input=False),
        WarningKind("pixel_size_default", doubts_input=False),
        WarningKind("uncertainty_omitted", doubts_input=False),
        WarningKind("self_check_skipped", doubts_input=False),
    )
}
"""Every warning code the service sends, with its kind."""


@dataclass(frozen=True)
class RequestWarning:
    """One warning about a request: ``code`` (stable, snake_case) and ``message`` (for people)."""

    code: str
    message: str

    @property
    def doubts_input(self) -> bool:
        """Whether the warning's kind doubts the input (:data:`KINDS`; unknown codes do not)."""
        kind = KINDS.get(self.code)
        return kind is not None and kind.doubts_input


def input_in_doubt(warnings: Iterable[RequestWarning]) -> bool:
    """Whether any of ``warnings`` puts the request's input in doubt (module doc)."""
    return any(w.doubts_input for w in warnings)


def doubting_code(warnings: Iterable[RequestWarning]) -> str | None:
    """The code of the first of ``warnings`` that doubts the input, None if none does."""
    return next((w.code for w in warnings if w.doubts_input), None)


def self_check_skipped(contacts: int, needed: int) -> RequestWarning:
    """``self_check_skipped``: ``contacts`` (after merging) are fewer than ``needed``."""
    return RequestWarning(
        "self_check_skipped",
        f"{contacts} contacts: the self-check needs at least {needed} to hold some out, so "
        "this answer carries no held-out error (heldout_mae_um); method=auto, if asked for, "
        "answered with its default method",
    )


def _encode(message: str) -> str:
    text = quote(message, safe=HEADER_SAFE)
    # HTTP drops spaces at a value's ends and around commas: keep a message's own edge spaces
    if text.startswith(" "):
        text = "%20" + text[1:]
    if text.endswith(" "):
        text = text[:-1] + "%20"
    return text


def to_header(warnings: Iterable[RequestWarning]) -> str:
    """The ``X-Warning-Messages`` value: ``code=message`` per warning, joined by ", ", each
    message percent-encoded as UTF-8 (``%``, ``,``, and every character outside printable
    ASCII as %XX, e.g. µ as %C2%B5), so the value is plain ASCII. Decode with
    :func:`from_header` (or split at ", ", then at the first "=", then any URL decoder:
    ``urllib.parse.unquote``, ``decodeURIComponent``)."""
    return ", ".join(f"{w.code}={_encode(w.message)}" for w in warnings)


def from_header(value: str) -> list[RequestWarning]:
    """The warnings of an ``X-Warning-Messages`` value (:func:`to_header`'s inverse)."""
    out = []
    for entry in value.split(","):
        code, _, message = entry.strip().partition("=")
        if code:
            out.append(RequestWarning(code, unquote(message)))
    return out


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
