"""`celldepth complete IMAGE CONTACTS --url URL -o depth.tif`: ask a server for the height map.

The output format follows the suffix: .tif/.tiff (float32 µm), .npy (float32 µm), .png
(uint16 nanometres).
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

from service.client.cli_common import add_connection_arguments, client_from
from service.client.exceptions import CellDepthClientError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="PNG/TIFF/JPEG/BMP image")
    parser.add_argument(
        "contacts", type=Path, help="contacts: JSON array or CSV x,y,height_um[,kind]"
    )
    parser.add_argument("-o", "--output", type=Path, default=Path("depth.tif"))
    parser.add_argument("--method", help="network (default), delaunay, nearest, bilinear, ellipse")
    parser.add_argument("--pixel-size-um", type=float, help="µm per pixel (default: the model's)")
    parser.add_argument(
        "--tta",
        choices=["none", "hflip", "flip4", "d4"],
        help="network's test-time ensemble (default: the server's; none = one pass, fastest)",
    )
    add_connection_arguments(parser)


def write_depth(path: Path, depth: np.ndarray) -> None:
    """Save float32 (H, W) µm as .tif/.tiff, .npy or .png (uint16 nm), chosen by suffix."""
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        import tifffile

        tifffile.imwrite(path, depth.astype(np.float32), photometric="minisblack")
    elif suffix == ".npy":
        buf = io.BytesIO()
        np.save(buf, depth.astype("<f4"), allow_pickle=False)
        path.write_bytes(buf.getvalue())
    elif suffix == ".png":
        import cv2

        nm = np.clip(np.round(np.nan_to_num(depth.astype(np.float64)) * 1000.0), 0, 65535)
        ok, data = cv2.imencode(".png", nm.astype(np.uint16))
        if not ok:
            raise OSError("PNG encoding failed")
        path.write_bytes(data.tobytes())
    else:
        raise ValueError(f"unknown output format {suffix!r}: use .tif, .npy or .png")


def run(args: argparse.Namespace) -> int:
    try:
        with client_from(args) as client:
            result = client.complete(
                args.image, args.contacts, args.pixel_size_um, args.method, args.tta
            )
        write_depth(args.output, result.depth)
    except CellDepthClientError as exc:
        print(f"celldepth complete: {exc}", file=sys.stderr)
        for err in exc.errors:
            print(f"  {err}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"celldepth complete: {exc}", file=sys.stderr)
        return 1
    h, w = result.depth.shape
    print(
        f"wrote {args.output}: {w}x{h} float32 µm, method {result.method}, "
        f"model {result.model['name']} {result.model['version']} (tta {result.tta}), "
        f"{result.contacts_used} contacts, request {result.request_id}",
        file=sys.stderr,
    )
    return 0
