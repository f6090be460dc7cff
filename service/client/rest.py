"""REST transport of the SDK (httpx). One attempt per call; retries live in DepthClient."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import httpx

from celldepth.client.exceptions import (
    CellDepthClientError,
    FieldViolation,
    TransportError,
    for_status,
)
from celldepth.client.types import DepthResult, RequestWarning, Target
from celldepth.core.warnings import from_header


def _retry_after(response: httpx.Response) -> float | None:
    value = response.headers.get("retry-after")
    try:
        return float(value) if value is not None else None
    except ValueError:
        return None


def error_from(response: httpx.Response) -> CellDepthClientError:
    """The typed exception of a non-2xx answer (RFC 9457 body when there is one)."""
    status = response.status_code
    try:
        body = response.json()
    except ValueError:
        body = {}
    if not isinstance(body, dict):
        body = {}
    errors = [
        FieldViolation(str(e.get("field", "")), str(e.get("reason", "")), e.get("index"))
        for e in body.get("errors") or []
        if isinstance(e, dict)
    ]
    detail = str(body.get("detail") or response.reason_phrase or f"HTTP {status}")
    rid = str(body.get("request_id") or response.headers.get("x-request-id", ""))
    return for_status(status)(detail, status, errors, rid, _retry_after(response))


def warnings_from_headers(headers: Mapping[str, str]) -> list[RequestWarning]:
    """The warnings of a /v1/complete answer read from its headers, as any representation
    (.npy, TIFF, PNG, .npz) carries them: ``X-Warning-Messages`` decoded into the RequestWarning
    objects the JSON answer's ``warnings`` give; from a server that sends only ``X-Warnings``,
    the codes with empty messages. ``headers``: case-insensitive (httpx.Headers)."""
    messages = headers.get("x-warning-messages")
    if messages is not None:
        return from_header(messages)
    codes = (c.strip() for c in headers.get("x-warnings", "").split(","))
    return [RequestWarning(code, "") for code in codes if code]


class RestTransport:
    def __init__(self, url: str, token: str | None, timeout: float | None) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.client = httpx.Client(base_url=url.rstrip("/"), headers=headers, timeout=timeout)

    def _send(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            response = self.client.request(method, path, **kwargs)
        except httpx.TimeoutException as exc:
            raise TransportError(f"timed out: {exc}") from exc
        except httpx.TransportError as exc:
            raise TransportError(f"cannot reach {self.client.base_url}: {exc}") from exc
        if response.status_code >= 400:
            raise error_from(response)
        return response

    def complete(
        self,
        image: bytes,
        contacts: bytes,
        pixel_size_um: float | None,
        method: str | None,
        tta: str | None = None,
        folds: int | None = None,
    ) -> DepthResult:
        data: dict[str, str] = {}
        if pixel_size_um is not None:
            data["pixel_size_um"] = repr(float(pixel_size_um))
        if method:
            data["method"] = method
        if tta:
            data["tta"] = tta
        if folds is not None:
            data["folds"] = str(int(folds))
        files = {
            "image": ("image", image, "application/octet-stream"),
            "contacts": ("contacts", contacts, "text/plain"),
        }
        headers = {"Accept": "application/json"}
        body = self._send("POST", "/v1/complete", files=files, data=data, headers=headers).json()
        return DepthResult.from_rest(body)

    def plan(
        self,
        image: bytes,
        count: int,
        strategy: str,
        seed: int,
        pixel_size_um: float | None,
        contacts: bytes | None = None,
    ) -> list[Target]:
        data = {"count": str(count), "strategy": strategy, "seed": str(seed)}
        if pixel_size_um is not None:
            data["pixel_size_um"] = repr(float(pixel_size_um))
        files = {"image": ("image", image, "application/octet-stream")}
        if contacts is not None:
            files["contacts"] = ("contacts", contacts, "text/plain")
        body = self._send("POST", "/v1/plan", files=files, data=data).json()
        return [Target(int(t["x"]), int(t["y"]), int(t["region"])) for t in body["targets"]]

    def model(self, full: bool = False) -> dict[str, Any]:
        params = {"full": "true"} if full else {}
        result: dict[str, Any] = self._send("GET", "/v1/model", params=params).json()
        return result

    def swap_model(self, path: str) -> dict[str, Any]:
        result: dict[str, Any] = self._send("POST", "/v1/admin/model", json={"path": path}).json()
        return result

    def ready(self) -> bool:
        try:
            return self.client.get("/readyz").status_code == 200
        except httpx.HTTPError:
            return False

    def close(self) -> None:
        self.client.close()
