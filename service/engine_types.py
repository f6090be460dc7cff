"""Requests and results of the engine (plain data shared by the engine and both transports)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from service.core import contacts, planner
from service.core.errors import NotReady
from service.core.warnings import RequestWarning

ContactsIn = bytes | str | Sequence[contacts.Contact] | np.ndarray


class NoNetworkModel(NotReady):
    """method=network on a server without a model: 503 like NotReady, but permanent, so it is
    sent without Retry-After (clients do not retry it)."""

    title = "No network model"


@dataclass
class CompleteRequest:
    """image: encoded PNG/TIFF/JPEG/BMP; contacts: JSON/CSV text, Contacts or (N,3) x, y, µm."""

    image: bytes
    contacts: ContactsIn
    pixel_size_um: float | None = None
    method: str | None = None
    request_id: str = ""
    tta: str | None = None  # test-time ensemble for this request; None: the server's


@dataclass
class CompleteResult:
    """depth: float32 (H, W) µm, same size as the input image; pixel_size_um: the pixel size
    used (µm per pixel, the request's or the default); warnings: likely mistakes in the request
    (service.core.warnings), also logged."""

    depth: np.ndarray
    method: str
    contacts_used: int
    contacts_merged: int
    pixel_size_um: float
    model: dict[str, str]
    request_id: str
    timings_ms: dict[str, float] = field(default_factory=dict)
    tta: str = "none"  # the test-time ensemble that ran ("none" for classical methods)
    warnings: list[RequestWarning] = field(default_factory=list)


@dataclass
class PlanRequest:
    image: bytes
    count: int
    strategy: str = "regions"
    seed: int = 0
    pixel_size_um: float | None = None
    tip_diameter_um: float | None = None
    request_id: str = ""


@dataclass
class PlanResult:
    targets: list[planner.Target]
    strategy: str
    request_id: str
    timings_ms: dict[str, float] = field(default_factory=dict)
