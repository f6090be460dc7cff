"""gRPC transport of the SDK (generated stubs from service/api/grpc/_gen; no server imports)."""

from __future__ import annotations

import json
import re
from typing import Any

import grpc
from google.protobuf.message import Message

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
from celldepth.client.types import DepthResult, Target

HEALTH_TIMEOUT_S = 5.0
VIOLATION = re.compile(r"^(?P<head>[^\[.]+)\[(?P<index>\d+)\](?P<rest>.*)$")
CLASSES: dict[grpc.StatusCode, tuple[type[CellDepthClientError], int]] = {
    grpc.StatusCode.INVALID_ARGUMENT: (InvalidInput, 400),
    grpc.StatusCode.UNAUTHENTICATED: (Unauthorized, 401),
    grpc.StatusCode.RESOURCE_EXHAUSTED: (Overloaded, 429),
    grpc.StatusCode.UNAVAILABLE: (NotReady, 503),
    grpc.StatusCode.DEADLINE_EXCEEDED: (TransportError, 504),
}


def _violations(err: grpc.RpcError) -> list[FieldViolation]:
    from google.rpc import error_details_pb2
    from grpc_status import rpc_status

    status = rpc_status.from_call(err)
    out: list[FieldViolation] = []
    for detail in status.details if status else []:
        bad = error_details_pb2.BadRequest()
        if detail.Unpack(bad):
            for v in bad.field_violations:
                m = VIOLATION.match(v.field)
                if m:
                    field = m["head"] + m["rest"]
                    out.append(FieldViolation(field, v.description, int(m["index"])))
                else:
                    out.append(FieldViolation(v.field, v.description))
    return out


def error_from(err: grpc.RpcError) -> CellDepthClientError:
    code = err.code()
    cls, status = CLASSES.get(code, (ServerError, 500))
    details = str(err.details())
    if code == grpc.StatusCode.UNAVAILABLE and "connect" in details.lower():
        cls = TransportError
    if code == grpc.StatusCode.RESOURCE_EXHAUSTED and "larger than max" in details:
        cls, status = InvalidInput, 413  # message over the limit: retrying cannot help
    trailing = dict(err.trailing_metadata() or ())
    retry = trailing.get("retry-after")
    return cls(
        str(err.details()),
        status,
        _violations(err),
        retry_after_s=float(retry) if retry else None,
    )


class GrpcTransport:
    """Calls of one gRPC channel; ``timeout`` is each call's deadline in seconds (None: none)."""

    def __init__(
        self, target: str, token: str | None, timeout: float | None, max_bytes: int
    ) -> None:
        from celldepth.api.grpc.build import load

        self.pb2, pb2_grpc = load()
        options = [
            ("grpc.max_receive_message_length", max_bytes),
            ("grpc.max_send_message_length", max_bytes),
        ]
        self.channel = grpc.insecure_channel(target.removeprefix("grpc://"), options=options)
        self.stub = pb2_grpc.DepthCompletionStub(self.channel)
        self.metadata = (("authorization", f"Bearer {token}"),) if token else ()
        self.timeout = timeout

    def _call(self, method: str, request: Message) -> Any:
        try:
            return getattr(self.stub, method)(request, timeout=self.timeout, metadata=self.metadata)
        except grpc.RpcError as err:
            raise error_from(err) from None

    def complete(
        self,
        image: bytes,
        contacts: bytes,
        pixel_size_um: float | None,
        method: str | None,
        tta: str | None = None,
        folds: int | None = None,
    ) -> DepthResult:
        req = self.pb2.CompleteRequest(
            image=image, contacts_text=contacts.decode("utf-8", "replace")
        )
        if pixel_size_um is not None:
            req.pixel_size_um = float(pixel_size_um)
        req.method = method or ""
        req.tta = tta or ""
        if folds is not None:
            req.folds = int(folds)
        return DepthResult.from_grpc(self._call("Complete", req))

    def plan(
        self,
        image: bytes,
        count: int,
        strategy: str,
        seed: int,
        pixel_size_um: float | None,
        contacts: bytes | None = None,
    ) -> list[Target]:
        req = self.pb2.PlanRequest(image=image, count=count, strategy=strategy, seed=seed)
        if pixel_size_um is not None:
            req.pixel_size_um = float(pixel_size_um)
        if contacts is not None:
            req.contacts_text = contacts.decode("utf-8", "replace")
        r = self._call("Plan", req)
        return [Target(t.x, t.y, t.region) for t in r.targets]

    def model(self, full: bool = False) -> dict[str, Any]:
        """GetModel's whole card, whatever ``full`` (REST's summary fields are all in it)."""
        from google.protobuf.json_format import MessageToDict

        card = MessageToDict(
            self._call("GetModel", self.pb2.GetModelRequest()),
            preserving_proto_field_name=True,
            always_print_fields_with_no_presence=True,
        )
        card["metrics"] = json.loads(card.pop("metrics_json", "") or "{}")
        card["metadata"] = json.loads(card.pop("metadata_json", "") or "{}")
        return card

    def ready(self) -> bool:
        from grpc_health.v1 import health_pb2, health_pb2_grpc

        stub = health_pb2_grpc.HealthStub(self.channel)
        req = health_pb2.HealthCheckRequest(service="celldepth.v1.DepthCompletion")
        try:
            answer = stub.Check(
                req, timeout=min(self.timeout or HEALTH_TIMEOUT_S, HEALTH_TIMEOUT_S)
            )
        except grpc.RpcError:
            return False
        return bool(answer.status == health_pb2.HealthCheckResponse.SERVING)

    def close(self) -> None:
        self.channel.close()
