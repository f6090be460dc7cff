"""What DepthClient asks of a transport: :class:`Transport`, implemented by
celldepth.client.rest.RestTransport and celldepth.client.grpc_transport.GrpcTransport.

One attempt per call (DepthClient retries); failures raise celldepth.client.exceptions.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from celldepth.client.types import DepthResult, Target


class Transport(Protocol):
    """The calls both transports answer; image and contacts are the encoded bytes the SDK
    built (celldepth.client.types.image_bytes, contacts_payload)."""

    def complete(
        self,
        image: bytes,
        contacts: bytes,
        pixel_size_um: float | None,
        method: str | None,
        tta: str | None = None,
        folds: int | None = None,
    ) -> DepthResult:
        """One /v1/complete (gRPC Complete): the dense map of ``image`` from ``contacts``;
        ``folds``: the self-check's (None: the server's default, 0: none)."""
        ...

    def plan(
        self,
        image: bytes,
        count: int,
        strategy: str,
        seed: int,
        pixel_size_um: float | None,
        contacts: bytes | None = None,
    ) -> list[Target]:
        """One /v1/plan (gRPC Plan); ``contacts``: those taken so far (strategy ``next``)."""
        ...

    def model(self, full: bool = False) -> dict[str, Any]:
        """The server's model card as JSON (gRPC: always the whole card)."""
        ...

    def ready(self) -> bool:
        """Whether the server answers ready (False when it cannot be reached)."""
        ...

    def close(self) -> None:
        """Release the connection (httpx client, gRPC channel)."""
        ...


@runtime_checkable
class SwapsModels(Protocol):
    """A transport that also reaches the admin route (REST only)."""

    def swap_model(self, path: str) -> dict[str, Any]:
        """POST /v1/admin/model: serve the ONNX file at ``path`` (on the server's disk)."""
        ...
