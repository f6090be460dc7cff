"""`celldepth complete IMAGE CONTACTS --url URL -o depth.tif`: ask a server for the height map.

The output format follows the suffix (:data:`FORMATS`): .tif/.tiff float32 µm, calibrated in µm
as Fiji reads it; .npy float32 µm; .png uint16 nanometres; .json the REST answer's JSON
(``depth_b64``: little-endian float32 µm, row-major, with the metadata and the uncertainty).
``--uncertainty FILE`` also writes the per-pixel uncertainty σ (µm, the Laplace scale of the
error: E|error| = σ) in the format of its suffix (.tif/.tiff/.npy/.png); a method without one
(the classical fills) writes the depth and exits 1 saying so. An existing output is kept unless
``--force`` is given (exit code 2, like every usage error).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from celldepth.client.cli_common import add_connection_arguments, client_from, refuse_overwrite
from celldepth.client.exceptions import CellDepthClientError
from celldepth.client.types import DepthResult
from celldepth.core import depthio, symmetry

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
    parser.add_argument(
        "--uncertainty",
        type=Path,
        help="also write the per-pixel uncertainty σ (µm) here: .tif (default), .npy or .png",
    )
    parser.add_argument(
        "--method",
        help="auto (default), network, delaunay, nearest, bilinear, ellipse, edge-aware",
    )
    parser.add_argument(
        "--folds",
        type=int,
        help="self-check folds, 2-10 (default: the server's, 5); 0 = no self-check",
    )
    parser.add_argument("--pixel-size-um", type=float, help="µm per pixel (default: the model's)")
    parser.add_argument(
        "--tta",
        choices=list(symmetry.MODES),
        help="network's test-time ensemble (default: the server's; none = one pass, fastest)",
    )
    add_connection_arguments(parser)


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
        data = json.dumps(result.to_rest()).encode()
    else:
        raise ValueError(f"unknown output format {suffix!r}: use {', '.join(FORMATS)}")
    with path.open("wb" if force else "xb") as out:
        out.write(data)


def write_uncertainty(path: Path, result: DepthResult, force: bool = False) -> None:
    """Save the float32 (H, W) µm uncertainty σ like :func:`write_depth` (not as .json).

    Raises ValueError when the answer has no uncertainty or the suffix is .json.
    """
    if result.uncertainty is None:
        raise ValueError(f"method {result.method} answers without an uncertainty map")
    if path.suffix.lower() == ".json":
        raise ValueError("--uncertainty: use .tif, .tiff, .npy or .png (.json is the answer)")
    write_depth(path, dataclasses.replace(result, depth=result.uncertainty), force)


def _usage_error(args: argparse.Namespace) -> str | None:
    if args.output.suffix.lower() not in FORMATS:
        return f"unknown output format {args.output.suffix!r}: use {', '.join(FORMATS)}"
    unc = args.uncertainty
    if unc is not None and (unc.suffix.lower() not in FORMATS or unc.suffix.lower() == ".json"):
        return f"unknown --uncertainty format {unc.suffix!r}: use .tif, .tiff, .npy or .png"
    if unc is not None and unc.resolve() == args.output.resolve():
        return "--uncertainty must name another file than --output"
    return refuse_overwrite(args.output, args.force) or (
        refuse_overwrite(unc, args.force) if unc is not None else None
    )


def run(args: argparse.Namespace) -> int:
    problem = _usage_error(args)
    if problem:
        print(f"celldepth complete: {problem}", file=sys.stderr)
        return 2
    try:
        with client_from(args) as client:
            result = client.complete(
                args.image, args.contacts, args.pixel_size_um, args.method, args.tta, args.folds
            )
        write_depth(args.output, result, args.force)
        if args.uncertainty is not None:
            write_uncertainty(args.uncertainty, result, args.force)
    except FileExistsError as exc:
        existing = Path(exc.filename) if exc.filename else args.output
        print(f"celldepth complete: {refuse_overwrite(existing, False)}", file=sys.stderr)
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
    print(self_check_line(result), file=sys.stderr)
    if result.uncertainty is not None and args.uncertainty is not None:
        print(
            f"σ map ({result.uncertainty_source}) in {args.uncertainty}",
            file=sys.stderr,
        )
    return 0


def self_check_line(result: DepthResult) -> str:
    """One line on how the answer checked itself: the held-out MAE with its interval and the
    candidates compared, or why there is none."""
    check = result.self_check
    if result.heldout_mae_um is not None and result.heldout_mae_ci_um is not None:
        low, high = result.heldout_mae_ci_um
        others = ", ".join(f"{name} {mae:.3f}" for name, mae in check.candidates.items())
        chose = f"; method=auto compared {others} µm" if check.chosen_by == "auto" else ""
        return (
            f"held-out MAE {result.heldout_mae_um:.3f} µm (95 % {low:.3f}-{high:.3f}), "
            f"{check.contacts_scored} contacts in {check.folds} folds{chose}"
        )
    if check.status == "withheld":
        return f"held-out MAE withheld: warning {check.reason} doubts the input"
    if result.expected_mae_um is not None:
        return (
            f"no self-check ({check.status}); expected MAE {result.expected_mae_um:.3f} µm "
            f"(uncertainty from {result.uncertainty_source})"
        )
    return f"no self-check ({check.status})"
