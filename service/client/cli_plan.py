"""`celldepth plan IMAGE --count 300 --url URL`: where to place contacts.

``--next CONTACTS`` (a JSON/CSV file of the contacts taken so far) asks for strategy ``next``:
the ``--count`` targets that most reduce the map's expected error (needs the network model).

Writes CSV ``x,y,region`` (integer pixels, x = column, y = row; region id) to stdout or to
``-o FILE``; an existing FILE is kept unless ``--force`` is given (exit code 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from celldepth.client.cli_common import add_connection_arguments, client_from, refuse_overwrite
from celldepth.client.exceptions import CellDepthClientError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="PNG/TIFF/JPEG/BMP image")
    parser.add_argument("--count", type=int, default=300)
    parser.add_argument(
        "--strategy",
        default="regions",
        help="regions (default), uniform, ellipse5 (next: use --next CONTACTS)",
    )
    parser.add_argument(
        "--next",
        type=Path,
        metavar="CONTACTS",
        help="contacts taken so far (JSON/CSV): plan the next --count where the map is least "
        "certain (strategy next)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pixel-size-um", type=float)
    parser.add_argument("-o", "--output", type=Path, help="CSV file (default: stdout)")
    parser.add_argument("-f", "--force", action="store_true", help="overwrite an existing output")
    add_connection_arguments(parser)


def run(args: argparse.Namespace) -> int:
    problem = refuse_overwrite(args.output, args.force) if args.output is not None else None
    if problem:
        print(f"celldepth plan: {problem}", file=sys.stderr)
        return 2
    try:
        with client_from(args) as client:
            if args.next is not None:
                targets = client.plan_next(args.image, args.next, args.count, args.pixel_size_um)
            else:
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
        return 0
    try:
        with args.output.open("w" if args.force else "x", encoding="utf-8") as out:
            out.write(text)
    except FileExistsError:
        print(f"celldepth plan: {refuse_overwrite(args.output, False)}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"celldepth plan: {exc}", file=sys.stderr)
        return 1
    print(
        f"wrote {args.output}: CSV x,y,region, {len(targets)} targets (integer pixels, "
        f"x = column, y = row)",
        file=sys.stderr,
    )
    return 0
