"""Every gRPC case of the hostile suite against the one live server: never INTERNAL or UNKNOWN;
every INVALID_ARGUMENT carries google.rpc.BadRequest naming the field at fault."""

from __future__ import annotations

from typing import Any

import grpc
import pytest
from google.rpc import error_details_pb2
from grpc_status import rpc_status

from tests.hostile.cases_grpc import AUTH, GrpcCase, grpc_cases
from tests.hostile.conftest import Hostile

CASES = grpc_cases()
SERVICE = "/celldepth.v1.DepthCompletion/"


def call(channel: grpc.Channel, token: str, case: GrpcCase) -> tuple[grpc.StatusCode, Any]:
    """(status code, the RpcError or None) of one unary call, request bytes sent as they are."""
    pairs = (AUTH,) if case.metadata is None else case.metadata
    metadata = [(k, v.format(token=token)) for k, v in pairs]
    path = case.rpc if case.rpc.startswith("/") else SERVICE + case.rpc
    raw = isinstance(case.request, bytes)
    method = channel.unary_unary(
        path,
        request_serializer=(lambda b: b) if raw else (lambda m: m.SerializeToString()),
        response_deserializer=lambda b: b,
    )
    try:
        method(case.request, metadata=metadata, timeout=case.timeout)
    except grpc.RpcError as err:
        return err.code(), err
    return grpc.StatusCode.OK, None


def _plain(field: str) -> str:
    """``contacts[3].kind`` -> ``contacts.kind`` (REST's naming)."""
    head, _, rest = field.partition("[")
    return head + (rest.partition("]")[2] if rest else "")


def check(code: grpc.StatusCode, err: Any, case: GrpcCase) -> None:
    details = err.details() if err is not None else ""
    assert code not in (grpc.StatusCode.INTERNAL, grpc.StatusCode.UNKNOWN), details
    assert code in case.codes, f"{code}, expected {case.codes}: {details[:600]}"
    if err is not None:
        assert details and len(details) < 16_000, f"{len(details or '')} characters of details"
    if code != grpc.StatusCode.INVALID_ARGUMENT:
        return
    status = rpc_status.from_call(err)
    assert status is not None and status.details, "INVALID_ARGUMENT without BadRequest details"
    bad = error_details_pb2.BadRequest()
    assert status.details[0].Unpack(bad) and bad.field_violations, status
    named = [_plain(v.field) for v in bad.field_violations]
    assert all(v.description for v in bad.field_violations), bad
    if case.field is not None:
        assert any(f == case.field or f.startswith(case.field + ".") for f in named), named


@pytest.mark.parametrize("name", list(CASES))
def test_grpc_case(channel: grpc.Channel, hostile: Hostile, name: str) -> None:
    code, err = call(channel, hostile.token, CASES[name])
    check(code, err, CASES[name])
