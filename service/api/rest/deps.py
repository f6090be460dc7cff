"""Typed FastAPI dependencies: the engine and the optional bearer token."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from celldepth.core.errors import FieldError, Unauthorized
from celldepth.engine import Engine

bearer = HTTPBearer(auto_error=False, description="the server's CELLDEPTH_API_TOKEN")


def get_engine(request: Request) -> Engine:
    engine: Engine = request.app.state.engine
    return engine


def require_token(
    request: Request,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> None:
    """Pass when no token is configured or the Authorization header carries it."""
    token = get_engine(request).settings.token()
    if token is None:
        return
    if creds is None:
        reason = "missing; send 'Authorization: Bearer TOKEN'"
        raise Unauthorized(f"bearer token {reason}", [FieldError("Authorization", reason)])
    if not hmac.compare_digest(creds.credentials.encode(), token.encode()):
        raise Unauthorized("bearer token is wrong", [FieldError("Authorization", "wrong token")])


EngineDep = Annotated[Engine, Depends(get_engine)]
