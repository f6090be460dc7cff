"""The grpcurl flow, in Python, with no .proto at hand: list services through server reflection,
describe them, build a request from the reflected descriptors, call it with JSON
(``grpcurl -plaintext -d '{...}' HOST:PORT celldepth.v1.DepthCompletion/Complete``); plus
grpc.health.v1 and the error model (INVALID_ARGUMENT + BadRequest, UNAUTHENTICATED)."""

from __future__ import annotations

import base64
import concurrent.futures
import json
from collections.abc import Callable, Iterator
from typing import Any

import grpc
import numpy as np
import pytest
from google.protobuf import descriptor_pool, json_format, message_factory
from google.protobuf.descriptor import ServiceDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorProto
from google.protobuf.message import Message
from google.rpc import error_details_pb2
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc
from grpc_status import rpc_status

from tests.contract import payloads as P
from tests.contract.conftest import Server

SERVICE = "celldepth.v1.DepthCompletion"
HEALTH = "grpc.health.v1.Health"
TIMEOUT_S = 30.0


@pytest.fixture(scope="module")
def channel(server: Server) -> Iterator[grpc.Channel]:
    options = [("grpc.max_receive_message_length", 64 * 1024 * 1024)]
    with grpc.insecure_channel(server.grpc_target, options=options) as ch:
        grpc.channel_ready_future(ch).result(timeout=TIMEOUT_S)
        yield ch


@pytest.fixture(scope="module")
def metadata(server: Server) -> list[tuple[str, str]]:
    return [("authorization", f"Bearer {server.token}")] if server.token else []


def reflect(channel: grpc.Channel, metadata: list[tuple[str, str]], **request: str) -> Any:
    """One ServerReflectionInfo round trip (the stream grpcurl opens)."""
    stub = reflection_pb2_grpc.ServerReflectionStub(channel)
    req = reflection_pb2.ServerReflectionRequest(**request)
    answers = stub.ServerReflectionInfo(iter([req]), metadata=metadata, timeout=TIMEOUT_S)
    answer = next(iter(answers))
    assert not answer.HasField("error_response"), answer.error_response
    return answer


def reflected_pool(
    channel: grpc.Channel, metadata: list[tuple[str, str]], symbol: str
) -> descriptor_pool.DescriptorPool:
    """A fresh DescriptorPool holding the file that defines ``symbol`` and all its imports."""
    pool = descriptor_pool.DescriptorPool()
    files: dict[str, FileDescriptorProto] = {}

    def fetch(answer: Any) -> None:
        for raw in answer.file_descriptor_response.file_descriptor_proto:
            proto = FileDescriptorProto.FromString(raw)
            files.setdefault(proto.name, proto)

    fetch(reflect(channel, metadata, file_containing_symbol=symbol))
    added: set[str] = set()

    def add(name: str) -> None:
        if name in added:
            return
        if name not in files:
            fetch(reflect(channel, metadata, file_by_filename=name))
        for dep in files[name].dependency:
            add(dep)
        pool.Add(files[name])
        added.add(name)

    for name in list(files):
        add(name)
    return pool


def call_json(
    channel: grpc.Channel,
    pool: descriptor_pool.DescriptorPool,
    method: str,
    body: dict[str, Any],
    metadata: list[tuple[str, str]],
) -> dict[str, Any]:
    """Call ``SERVICE/method`` with a JSON body, as ``grpcurl -d`` does; the answer as JSON."""
    service = pool.FindServiceByName(SERVICE)
    desc = service.methods_by_name[method]
    request_cls = message_factory.GetMessageClass(desc.input_type)
    response_cls = message_factory.GetMessageClass(desc.output_type)
    request = json_format.Parse(json.dumps(body), request_cls())
    rpc: Callable[..., Message] = channel.unary_unary(
        f"/{SERVICE}/{method}",
        request_serializer=lambda m: m.SerializeToString(),
        response_deserializer=response_cls.FromString,
    )
    answer = rpc(request, metadata=metadata, timeout=TIMEOUT_S)
    return dict(json_format.MessageToDict(answer, preserving_proto_field_name=True))


@pytest.fixture(scope="module")
def pool(channel: grpc.Channel, metadata: list[tuple[str, str]]) -> descriptor_pool.DescriptorPool:
    return reflected_pool(channel, metadata, SERVICE)


def test_reflection_lists_all_services(
    channel: grpc.Channel, metadata: list[tuple[str, str]]
) -> None:
    """grpcurl -plaintext HOST:PORT list"""
    answer = reflect(channel, metadata, list_services="")
    names = {s.name for s in answer.list_services_response.service}
    assert {SERVICE, HEALTH} <= names
    assert any(n.startswith("grpc.reflection.") for n in names), names


def test_reflection_describes_the_service(pool: descriptor_pool.DescriptorPool) -> None:
    """grpcurl -plaintext HOST:PORT describe celldepth.v1.DepthCompletion"""
    service: ServiceDescriptor = pool.FindServiceByName(SERVICE)
    methods = {m.name: (m.input_type.full_name, m.output_type.full_name) for m in service.methods}
    assert set(methods) == {"Complete", "Plan", "GetModel"}
    assert methods["Complete"][0] == "celldepth.v1.CompleteRequest"
    request = pool.FindMessageTypeByName("celldepth.v1.CompleteRequest")
    assert {"image", "contacts", "pixel_size_um", "method"} <= set(request.fields_by_name)
    contact = pool.FindMessageTypeByName("celldepth.v1.Contact")
    assert {"x", "y", "height_um", "kind"} <= set(contact.fields_by_name)


def test_json_complete_from_reflected_descriptors(
    channel: grpc.Channel, pool: descriptor_pool.DescriptorPool, metadata: list[tuple[str, str]]
) -> None:
    """grpcurl -plaintext -d '{"image": "<b64>", "contacts": [...], "method": "delaunay"}' ..."""
    rng = np.random.default_rng(11)
    contacts = P.plane_contacts(rng)
    # protobuf JSON: bytes as base64; field names as in the .proto or lowerCamelCase
    camel = [{"x": c["x"], "y": c["y"], "heightUm": c["height_um"]} for c in contacts[::2]]
    snake = [{"x": c["x"], "y": c["y"], "height_um": c["height_um"]} for c in contacts[1::2]]
    body = {"image": P.b64(P.png_bytes(rng)), "contacts": camel + snake, "method": "delaunay"}
    answer = call_json(channel, pool, "Complete", body, metadata)
    h, w = P.SHAPE
    assert (answer["width"], answer["height"]) == (w, h)
    assert answer["units"] == "um" and answer["dtype"] == "float32"
    depth = np.frombuffer(base64.b64decode(answer["depth"]), "<f4").reshape(h, w)
    yy, xx = np.mgrid[0:h, 0:w]
    np.testing.assert_allclose(depth, P.plane_height(xx, yy), atol=1e-3)
    assert answer["contacts_used"] == len(contacts)
    assert answer["request_id"]


def test_json_complete_with_contacts_text(
    channel: grpc.Channel, pool: descriptor_pool.DescriptorPool, metadata: list[tuple[str, str]]
) -> None:
    rng = np.random.default_rng(12)
    text = P.contacts_csv(P.plane_contacts(rng))
    body = {"image": P.b64(P.png_bytes(rng)), "contacts_text": text, "method": "nearest"}
    assert call_json(channel, pool, "Complete", body, metadata)["method"] == "nearest"


def test_json_plan_and_get_model(
    channel: grpc.Channel, pool: descriptor_pool.DescriptorPool, metadata: list[tuple[str, str]]
) -> None:
    rng = np.random.default_rng(13)
    shape = (96, 128)
    body = {"image": P.b64(P.png_bytes(rng, shape)), "count": 10, "strategy": "uniform"}
    targets = call_json(channel, pool, "Plan", body, metadata)["targets"]
    assert 1 <= len(targets) <= 10
    assert all(0 <= t.get("x", 0) < shape[1] and 0 <= t.get("y", 0) < shape[0] for t in targets)
    card = call_json(channel, pool, "GetModel", {}, metadata)
    assert {"delaunay", "nearest", "bilinear", "ellipse"} <= set(card["methods"])


def test_network_answers_or_is_unavailable(
    channel: grpc.Channel, pool: descriptor_pool.DescriptorPool, metadata: list[tuple[str, str]]
) -> None:
    """method=network: OK with a model bundled, else UNAVAILABLE (REST's documented 503)."""
    rng = np.random.default_rng(14)
    body = {
        "image": P.b64(P.png_bytes(rng)),
        "contacts": P.plane_contacts(rng),
        "method": "network",
    }
    card = call_json(channel, pool, "GetModel", {}, metadata)
    try:
        answer = call_json(channel, pool, "Complete", body, metadata)
    except grpc.RpcError as err:
        assert not card.get("network_available", False), err
        assert err.code() == grpc.StatusCode.UNAVAILABLE, err
        return
    assert card.get("network_available", False)
    assert answer["method"] == "network"


def test_health_serving_without_token(channel: grpc.Channel) -> None:
    """grpcurl -plaintext HOST:PORT grpc.health.v1.Health/Check (probes carry no token)."""
    stub = health_pb2_grpc.HealthStub(channel)
    for service in ("", SERVICE):
        answer = stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=TIMEOUT_S)
        assert answer.status == health_pb2.HealthCheckResponse.SERVING, service


def test_invalid_argument_has_bad_request_details(
    channel: grpc.Channel, pool: descriptor_pool.DescriptorPool, metadata: list[tuple[str, str]]
) -> None:
    rng = np.random.default_rng(15)
    contacts = P.plane_contacts(rng)
    contacts[4]["x"] = 10_000.0  # outside the image
    body = {"image": P.b64(P.png_bytes(rng)), "contacts": contacts, "method": "delaunay"}
    with pytest.raises(grpc.RpcError) as info:
        call_json(channel, pool, "Complete", body, metadata)
    err = info.value
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    status = rpc_status.from_call(err)
    assert status is not None, "no google.rpc.Status in the trailers"
    violations = []
    for detail in status.details:
        if detail.Is(error_details_pb2.BadRequest.DESCRIPTOR):
            bad = error_details_pb2.BadRequest()
            detail.Unpack(bad)
            violations += list(bad.field_violations)
    assert any(v.field.startswith("contacts") and v.description for v in violations), violations


def test_unauthenticated_without_token(
    server: Server, channel: grpc.Channel, pool: descriptor_pool.DescriptorPool
) -> None:
    if server.token is None:
        pytest.skip("server runs without CELLDEPTH_API_TOKEN")
    for metadata in ([], [("authorization", "Bearer wrong")]):
        with pytest.raises(grpc.RpcError) as info:
            call_json(channel, pool, "GetModel", {}, metadata)
        assert info.value.code() == grpc.StatusCode.UNAUTHENTICATED


def test_resource_exhausted_when_overloaded(
    server: Server,
    channel: grpc.Channel,
    pool: descriptor_pool.DescriptorPool,
    metadata: list[tuple[str, str]],
) -> None:
    """A burst over the admission limit: some RESOURCE_EXHAUSTED at once, the rest OK."""
    if server.queue_size is None or server.queue_size > 4:
        pytest.skip("admission limit unknown or large (set CELLDEPTH_QUEUE_SIZE <= 4)")
    rng = np.random.default_rng(16)
    shape = (480, 640)
    body = {
        "image": P.b64(P.png_bytes(rng, shape)),
        "contacts": P.plane_contacts(rng, shape, 300),
        "method": "ellipse",
    }

    def one() -> grpc.StatusCode:
        try:
            call_json(channel, pool, "Complete", body, metadata)
        except grpc.RpcError as err:
            return err.code()
        return grpc.StatusCode.OK

    codes: list[grpc.StatusCode] = []
    burst = 4 * server.queue_size + 4
    for _attempt in range(3):
        with concurrent.futures.ThreadPoolExecutor(burst) as workers:
            codes = list(workers.map(lambda _: one(), range(burst)))
        assert set(codes) <= {grpc.StatusCode.OK, grpc.StatusCode.RESOURCE_EXHAUSTED}, codes
        if grpc.StatusCode.RESOURCE_EXHAUSTED in codes:
            break
    assert grpc.StatusCode.RESOURCE_EXHAUSTED in codes and grpc.StatusCode.OK in codes, codes
