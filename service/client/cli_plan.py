"""`celldepth plan IMAGE --count 300 --url URL`: where to place contacts (CSV x,y,region)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from service.client.cli_common import add_connection_arguments, client_from
from service.client.exceptions import CellDepthClientError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="PNG/TIFF/JPEG/BMP image")
    parser.add_argument("--count", type=int, default=300)
    parser.add_argument(
        "--strategy", default="regions", help="regions (default), uniform, ellipse5"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pixel-size-um", type=float)
    parser.add_argument("-o", "--output", type=Path, help="CSV file (default: stdout)")
    add_connection_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        with client_from(args) as client:
            targets = client.plan(
                args.image, args.count, args.strategy, args.seed, args.pixel_size_um
            )
    except (CellDepthClientError, OSError, ValueError) as exc:
        print(f"celldepth plan: {exc}", file=sys.stderr)
        for err in getattr(exc, "errors", []):
            print(f"  {err}", file=sys.stderr)
        return 1
    text = "x,y,region\n" + "".join(f"{t.x},{t.y},{t.region}\n" for t in targets)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text)
        print(f"wrote {args.output}: {len(targets)} targets", file=sys.stderr)
    return 0
