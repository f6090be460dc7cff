"""`celldepth complete IMAGE CONTACTS --url URL -o depth.tif`: ask a server for the height map.

The output format follows the suffix (:data:`FORMATS`): .tif/.tiff float32 µm, calibrated in µm
as Fiji reads it; .npy float32 µm; .png uint16 nanometres; .json the REST answer's JSON
(``depth_b64``: little-endian float32 µm, row-major, with the metadata). An existing output is
kept unless ``--force`` is given (exit code 2, like every usage error).
"""

from __future__ import annotations

import argparse
import base64
import json
import sys
from pathlib import Path

import numpy as np

from service.client.cli_common import add_connection_arguments, client_from, refuse_overwrite
from service.client.exceptions import CellDepthClientError
from service.client.types import DepthResult
from service.core import depthio

# suffix -> what the file holds (said after writing it)
FORMATS = {
    ".tif": "TIFF float32 µm (ImageJ-calibrated, µm per pixel)",
    ".tiff": "TIFF float32 µm (ImageJ-calibrated, µm per pixel)",
    ".npy": "NumPy .npy float32 µm",
    ".png": "PNG uint16 nm (1 = 1 nm; 0..65.535 µm)",
    ".json": "JSON, depth_b64 = base64 float32 little-endian µm, row-major",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="PNG/TIFF/JPEG/BMP image")
    parser.add_argument(
        "contacts", type=Path, help="contacts: JSON array or CSV x,y,height_um[,kind]"
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=Path("depth.tif"),
        help="depth.tif (default), .npy, .png (uint16 nm) or .json",
    )
    parser.add_argument("-f", "--force", action="store_true", help="overwrite an existing output")
    parser.add_argument("--method", help="network (default), delaunay, nearest, bilinear, ellipse")
    parser.add_argument("--pixel-size-um", type=float, help="µm per pixel (default: the model's)")
    parser.add_argument(
        "--tta",
        choices=["none", "hflip", "flip4", "d4"],
        help="network's test-time ensemble (default: the server's; none = one pass, fastest)",
    )
    add_connection_arguments(parser)


def _json_answer(result: DepthResult) -> bytes:
    h, w = result.depth.shape
    body = {
        "width": w,
        "height": h,
        "units": "um",
        "dtype": "float32",
        "depth_b64": base64.b64encode(result.depth.astype("<f4").tobytes()).decode("ascii"),
        "pixel_size_um": result.pixel_size_um,
        "method": result.method,
        "model": result.model,
        "tta": result.tta,
        "contacts_used": result.contacts_used,
        "request_id": result.request_id,
        "warnings": [{"code": w.code, "message": w.message} for w in result.warnings],
    }
    return json.dumps(body).encode()


def write_depth(path: Path, result: DepthResult, force: bool = False) -> None:
    """Save the float32 (H, W) µm map in the format of the suffix (:data:`FORMATS`).

    Raises FileExistsError if ``path`` exists and not ``force``; ValueError for another suffix.
    """
    suffix = path.suffix.lower()
    depth = np.asarray(result.depth, np.float32)
    if suffix in (".tif", ".tiff"):
        data = depthio.encode_tiff_f32(depth, result.pixel_size_um)
    elif suffix == ".npy":
        data = depthio.encode_npy(depth)
    elif suffix == ".png":
        data = depthio.encode_png16(depth)
    elif suffix == ".json":
        data = _json_answer(result)
    else:
        raise ValueError(f"unknown output format {suffix!r}: use {', '.join(FORMATS)}")
    with path.open("wb" if force else "xb") as out:
        out.write(data)


def _usage_error(args: argparse.Namespace) -> str | None:
    if args.output.suffix.lower() not in FORMATS:
        return f"unknown output format {args.output.suffix!r}: use {', '.join(FORMATS)}"
    return refuse_overwrite(args.output, args.force)


def run(args: argparse.Namespace) -> int:
    problem = _usage_error(args)
    if problem:
        print(f"celldepth complete: {problem}", file=sys.stderr)
        return 2
    try:
        with client_from(args) as client:
            result = client.complete(
                args.image, args.contacts, args.pixel_size_um, args.method, args.tta
            )
        write_depth(args.output, result, args.force)
    except FileExistsError:
        print(f"celldepth complete: {refuse_overwrite(args.output, False)}", file=sys.stderr)
        return 2
    except CellDepthClientError as exc:
        print(f"celldepth complete: {exc}", file=sys.stderr)
        for err in exc.errors:
            print(f"  {err}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"celldepth complete: {exc}", file=sys.stderr)
        return 1
    for warning in result.warnings:
        print(f"celldepth complete: warning [{warning.code}]: {warning.message}", file=sys.stderr)
    h, w = result.depth.shape
    print(
        f"wrote {args.output}: {FORMATS[args.output.suffix.lower()]}, {w}x{h} px at "
        f"{result.pixel_size_um:g} µm/px, method {result.method}, "
        f"model {result.model['name']} {result.model['version']} (tta {result.tta}), "
        f"{result.contacts_used} contacts, request {result.request_id}",
        file=sys.stderr,
    )
    return 0
