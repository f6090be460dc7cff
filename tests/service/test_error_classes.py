"""Every server-side exception class lives in service/core/errors.py (the SDK's in
service/client/exceptions.py), each answer class's docstring names the status it becomes, and
the two transport tables give each class exactly that status."""

from __future__ import annotations

import ast
import builtins
import inspect
from pathlib import Path

import grpc
import pytest

from celldepth.api.grpc import errors as grpc_errors
from celldepth.api.rest import errors as rest_errors
from celldepth.core import errors

ROOT = Path(__file__).resolve().parents[2]
SERVICE = ROOT / "service"
HOMES = {SERVICE / "core" / "errors.py", SERVICE / "client" / "exceptions.py"}
BUILTIN_EXCEPTIONS = {
    name
    for name, value in vars(builtins).items()
    if isinstance(value, type) and issubclass(value, BaseException)
}
C = grpc.StatusCode
# class -> (REST status, problem slug, gRPC code); REST-only classes fall to INTERNAL in gRPC
ANSWERS: dict[type[errors.CellDepthError], tuple[int, str, grpc.StatusCode]] = {
    errors.MalformedInput: (400, "malformed-input", C.INVALID_ARGUMENT),
    errors.Unauthorized: (401, "unauthorized", C.UNAUTHENTICATED),
    errors.Forbidden: (403, "forbidden", C.INTERNAL),
    errors.NotAcceptable: (406, "not-acceptable", C.INTERNAL),
    errors.RequestTimeout: (408, "request-timeout", C.INTERNAL),
    errors.SwapInProgress: (409, "swap-in-progress", C.INTERNAL),
    errors.PayloadTooLarge: (413, "payload-too-large", C.INVALID_ARGUMENT),
    errors.UnsupportedMediaType: (415, "unsupported-media-type", C.INVALID_ARGUMENT),
    errors.InvalidInput: (422, "invalid-input", C.INVALID_ARGUMENT),
    errors.Overloaded: (429, "overloaded", C.RESOURCE_EXHAUSTED),
    errors.NotReady: (503, "not-ready", C.UNAVAILABLE),
    errors.NoNetworkModel: (503, "not-ready", C.UNAVAILABLE),
}


def exception_classes(files: list[Path]) -> dict[str, Path]:
    """{class name: file} of every class deriving (through any chain of classes defined in
    ``files``) from a builtin exception."""
    defined: list[tuple[str, list[str], Path]] = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = [
                    b.attr if isinstance(b, ast.Attribute) else getattr(b, "id", "")
                    for b in node.bases
                ]
                defined.append((node.name, bases, path))
    found: dict[str, Path] = {}
    known = set(BUILTIN_EXCEPTIONS)
    grew = True
    while grew:
        grew = False
        for name, bases, path in defined:
            if name not in found and known.intersection(bases):
                found[name], grew = path, True
                known.add(name)
    return found


def test_no_other_module_of_service_defines_an_exception() -> None:
    files = sorted(p for p in SERVICE.rglob("*.py") if "_gen" not in p.parts)
    found = exception_classes(files)
    assert {"CellDepthError", "NoNetworkModel", "ModelError", "DatasetError"} <= set(found)
    elsewhere = {n: str(p.relative_to(ROOT)) for n, p in found.items() if p not in HOMES}
    assert elsewhere == {}


def test_the_scan_follows_chains_of_subclasses(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text(
        "class A(ValueError): ...\nclass B(A): ...\nclass C(errors.B): ...\nclass D(dict): ...\n",
        encoding="utf-8",
    )
    assert set(exception_classes([probe])) == {"A", "B", "C"}


def test_every_answer_class_is_in_the_table() -> None:
    classes = {
        cls
        for _, cls in inspect.getmembers(errors, inspect.isclass)
        if issubclass(cls, errors.CellDepthError) and cls is not errors.CellDepthError
    }
    assert classes == set(ANSWERS)


@pytest.mark.parametrize("cls", list(ANSWERS), ids=lambda c: c.__name__)
def test_each_transport_maps_the_class_to_its_status(cls: type[errors.CellDepthError]) -> None:
    status, slug, code = ANSWERS[cls]
    exc = cls("detail")
    assert rest_errors.status_of(exc) == (status, slug)
    assert grpc_errors.code_of(exc) == code


@pytest.mark.parametrize("cls", list(ANSWERS), ids=lambda c: c.__name__)
def test_each_docstring_names_the_status(cls: type[errors.CellDepthError]) -> None:
    status, _, code = ANSWERS[cls]
    doc = " ".join((cls.__doc__ or "").split())
    assert f"REST {status}" in doc
    assert ("REST only" in doc) == (code == C.INTERNAL)
    if code != C.INTERNAL:
        assert f"gRPC {code.name}" in doc


def test_an_unmapped_error_is_internal() -> None:
    exc = errors.CellDepthError("detail")
    assert rest_errors.status_of(exc) == (500, "internal-error")
    assert grpc_errors.code_of(exc) == C.INTERNAL


def test_only_a_temporary_unavailable_carries_retry_after() -> None:
    def retry_after(exc: errors.CellDepthError) -> list[str | bytes]:
        return [v for k, v in grpc_errors.to_status(exc).trailing_metadata if k == "retry-after"]

    assert retry_after(errors.NotReady("warming")) == ["1"]
    assert retry_after(errors.NoNetworkModel("none")) == []
    assert retry_after(errors.Overloaded("busy", retry_after_s=2.5)) == ["3"]
