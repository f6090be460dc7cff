"""Both SDK transports implement celldepth.client.transport.Transport: mypy checks it where
DepthClient assigns them to its ``_transport: Transport``; here the same at run time, method by
method (parameter names, kinds, defaults and annotations), plus the REST-only admin call."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest

from celldepth.client import DepthClient
from celldepth.client.grpc_transport import GrpcTransport
from celldepth.client.rest import RestTransport
from celldepth.client.transport import SwapsModels, Transport

TRANSPORTS = [RestTransport, GrpcTransport]


def protocol_methods(proto: type) -> dict[str, Callable[..., object]]:
    """The methods a Protocol declares (its own, not typing's machinery)."""
    return {
        name: value
        for name, value in vars(proto).items()
        if inspect.isfunction(value) and not name.startswith("_")
    }


def shape(fn: Callable[..., object]) -> list[tuple[str, object, object, object]]:
    """(name, kind, default, annotation) of each parameter, then ("return", annotation)."""
    sig = inspect.signature(fn)
    params = [(p.name, p.kind, p.default, p.annotation) for p in sig.parameters.values()]
    return [*params, ("return", None, None, sig.return_annotation)]


def test_the_protocols_declare_the_calls_the_client_makes() -> None:
    assert set(protocol_methods(Transport)) == {"complete", "plan", "model", "ready", "close"}
    assert set(protocol_methods(SwapsModels)) == {"swap_model"}


@pytest.mark.parametrize("transport", TRANSPORTS, ids=lambda t: t.__name__)
def test_each_transport_has_every_method_of_the_protocol(transport: type) -> None:
    for name, declared in protocol_methods(Transport).items():
        implemented = getattr(transport, name, None)
        assert callable(implemented), f"{transport.__name__} lacks {name}"
        assert shape(implemented) == shape(declared), f"{transport.__name__}.{name}"


def test_only_rest_reaches_the_admin_route() -> None:
    declared = protocol_methods(SwapsModels)["swap_model"]
    assert shape(RestTransport.swap_model) == shape(declared)
    assert not hasattr(GrpcTransport, "swap_model")


def test_swap_model_over_grpc_is_refused_before_any_call() -> None:
    client = DepthClient("127.0.0.1:9", transport="grpc", retries=0)
    with client, pytest.raises(ValueError, match="REST transport"):
        client.swap_model("/models/other.onnx")


def test_a_transport_that_differs_is_caught() -> None:
    class Partial:
        def complete(self, image: bytes) -> None: ...

    assert shape(Partial.complete) != shape(protocol_methods(Transport)["complete"])
    assert not isinstance(Partial(), SwapsModels)
    rest = RestTransport("http://127.0.0.1:9", None, 1.0)
    try:
        assert isinstance(rest, SwapsModels)
    finally:
        rest.close()
