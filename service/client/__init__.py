"""celldepth client SDK: ``DepthClient(url).complete(image, contacts) -> DepthResult``.

Imports neither onnxruntime nor torch (nor the server's engine).
"""

from __future__ import annotations

from celldepth.client.client import DepthClient
from celldepth.client.exceptions import (
    CellDepthClientError,
    FieldViolation,
    InvalidInput,
    NotReady,
    Overloaded,
    ServerError,
    TransportError,
    Unauthorized,
)
from celldepth.client.types import DepthResult, RequestWarning, Target

__all__ = [
    "CellDepthClientError",
    "DepthClient",
    "DepthResult",
    "FieldViolation",
    "InvalidInput",
    "NotReady",
    "Overloaded",
    "RequestWarning",
    "ServerError",
    "Target",
    "TransportError",
    "Unauthorized",
]
