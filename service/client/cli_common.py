"""Flags shared by `celldepth complete` and `celldepth plan`."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from celldepth.client.client import DepthClient

DEFAULT_URL = "http://127.0.0.1:8080"


def add_connection_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--url",
        default=os.environ.get("CELLDEPTH_URL", DEFAULT_URL),
        help=f"server: http://HOST:PORT (REST) or HOST:PORT with --transport grpc "
        f"(default $CELLDEPTH_URL or {DEFAULT_URL})",
    )
    parser.add_argument("--transport", choices=("rest", "grpc"), default="rest")
    parser.add_argument(
        "--token",
        default=os.environ.get("CELLDEPTH_API_TOKEN"),
        help="bearer token (default $CELLDEPTH_API_TOKEN)",
    )
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per attempt")
    parser.add_argument("--retries", type=int, default=3, help="retries on 429/503")


def client_from(args: argparse.Namespace) -> DepthClient:
    return DepthClient(
        args.url,
        transport=args.transport,
        token=args.token,
        timeout=args.timeout,
        retries=args.retries,
    )


def refuse_overwrite(path: Path, force: bool) -> str | None:
    """Why ``path`` may not be written (it exists and ``force`` is off), or None if it may."""
    if force or not path.exists():
        return None
    return f"{path} exists; not overwritten (use --force to replace it)"
