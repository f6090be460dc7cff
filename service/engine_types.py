"""Requests and results of the engine (plain data shared by the engine and both transports).

Results are built with keywords only; celldepth.api.wire is their one map to the wire (REST JSON,
headers, gRPC), and a field it does not map fails tests/service/test_wire.py."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from celldepth.core import contacts, planner
from celldepth.core.selfcheck import SelfCheck
from celldepth.core.warnings import RequestWarning

ContactsIn = bytes | str | Sequence[contacts.Contact] | np.ndarray


@dataclass
class CompleteRequest:
    """image: encoded PNG/TIFF/JPEG/BMP; contacts: JSON/CSV text, Contacts or (N,3) x, y, µm."""

    image: bytes
    contacts: ContactsIn
    pixel_size_um: float | None = None
    method: str | None = None
    request_id: str = ""
    tta: str | None = None  # test-time ensemble for this request; None: the server's
    folds: int | None = None  # self-check folds (0: none); None: celldepth.core.selfcheck's


@dataclass(kw_only=True)
class CompleteResult:
    """depth: float32 (H, W) µm, same size as the input image; pixel_size_um: the pixel size
    used (µm per pixel, the request's or the default); warnings: likely mistakes in the request
    (celldepth.core.warnings), also logged; uncertainty: float32 (H, W) µm, the per-pixel Laplace
    scale σ of the error (E|error| = σ; celldepth.core.uncertainty) or None, uncertainty_source
    where it came from ("head", "ensemble-spread" or "none"); heldout_mae_um: the map's MAE
    (µm) measured at the request's own held-out contacts with its 95 % interval
    heldout_mae_ci_um (low, high) (both None unless the self-check measured it and no warning
    doubts the input: celldepth.core.selfcheck, celldepth.core.warnings.KINDS); self_check: the
    check's report; expected_mae_um: heldout_mae_um when measured, else the mean of σ over the
    frame (None without σ, and when a warning doubts the input)."""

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
    uncertainty: np.ndarray | None = None
    uncertainty_source: str = "none"
    expected_mae_um: float | None = None
    heldout_mae_um: float | None = None
    heldout_mae_ci_um: tuple[float, float] | None = None
    self_check: SelfCheck = field(default_factory=lambda: SelfCheck("off"))


@dataclass
class PlanRequest:
    """strategy ``next`` needs ``contacts`` (those taken so far, as for CompleteRequest)."""

    image: bytes
    count: int
    strategy: str = "regions"
    seed: int = 0
    pixel_size_um: float | None = None
    tip_diameter_um: float | None = None
    request_id: str = ""
    contacts: ContactsIn | None = None


@dataclass(kw_only=True)
class PlanResult:
    """expected_mae_um: strategy ``next`` only, the expected MAE (µm) of the map from the
    contacts taken so far, before the planned ones."""

    targets: list[planner.Target]
    strategy: str
    request_id: str
    timings_ms: dict[str, float] = field(default_factory=dict)
    expected_mae_um: float | None = None
