"""Make the example scenes in examples/ from the project's simulator (reproducible, seeded).

Run from the repository root (needs the `serve` extra, which `make serve` installs)::

    python examples/make_examples.py            # rewrites examples/*.png|csv|json|tif
    python examples/make_examples.py --out DIR  # somewhere else (the README test compares)

Each scene is one ``celldepth-train simulate --count 1`` run (scene 0 of its seed), converted to
the files a user sends: the image (8-bit grey PNG, 640×480, 0.293 µm/px), its ~300 planned
contacts as CSV and as the JSON array REST accepts, the true height (float32 µm TIFF, zlib) for
comparison, and for bright field a ready gRPC ``Complete`` request for grpcurl.
"""

from __future__ import annotations

import argparse
import base64
import csv
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import tifffile

HERE = Path(__file__).resolve().parent
PIXEL_SIZE_UM = 0.293
# name -> simulator flags (the seed picks the scene; scene 0 of that seed is used)
SCENES: dict[str, list[str]] = {
    "brightfield": ["--seed", "25", "--modality", "brightfield", "--confluence", "0.5", "0.8"],
    "phase": ["--seed", "22", "--modality", "phase", "--confluence", "0.5", "0.8"],
}
COMMON_FLAGS = ["--count", "1", "--contacts", "300", "--strategy", "regions", "--workers", "1"]


def simulate_command(name: str, out: str) -> list[str]:
    """The ``celldepth-train simulate`` arguments that make scene ``name`` in folder ``out``."""
    return ["simulate", "--out", out, *SCENES[name], *COMMON_FLAGS]


def contacts_json(csv_text: str) -> list[dict[str, Any]]:
    """The CSV rows ``x,y,height_um,kind`` as the JSON array REST accepts (same numbers)."""
    rows = list(csv.DictReader(csv_text.splitlines()))
    return [
        {
            "x": float(r["x"]),
            "y": float(r["y"]),
            "height_um": float(r["height_um"]),
            "kind": r["kind"],
        }
        for r in rows
    ]


def write_scene(name: str, dataset_dir: Path, out: Path) -> dict[str, Any]:
    """Convert scene 0 of ``dataset_dir`` into ``out/NAME*`` files; returns its manifest entry."""
    stem = "scene_0000"
    shutil.copyfile(dataset_dir / "images" / f"{stem}.png", out / f"{name}.png")
    csv_text = (dataset_dir / "contacts" / f"{stem}.csv").read_text()
    (out / f"{name}-contacts.csv").write_text(csv_text)
    contacts = contacts_json(csv_text)
    lines = ",\n".join(json.dumps(c) for c in contacts)
    (out / f"{name}-contacts.json").write_text(f"[\n{lines}\n]\n")
    height = tifffile.imread(dataset_dir / "depth" / f"{stem}.tif")
    tifffile.imwrite(out / f"{name}-height.tif", height, compression="zlib")
    scene = json.loads((dataset_dir / "scenes.jsonl").read_text().splitlines()[0])
    return {
        "command": "celldepth-train " + " ".join(simulate_command(name, "DIR")),
        "image": f"{name}.png",
        "contacts": [f"{name}-contacts.csv", f"{name}-contacts.json"],
        "true_height": f"{name}-height.tif",
        "contacts_count": len(contacts),
        "max_height_um": round(float(height.max()), 3),
        "modality": scene["modality"],
        "confluence": scene["confluence"],
        "cells": scene["n_cells"],
    }


def grpc_request(out: Path, name: str) -> None:
    """``out/NAME-grpc.json``: a ``celldepth.v1.CompleteRequest`` in protobuf JSON (grpcurl -d)."""
    image = base64.b64encode((out / f"{name}.png").read_bytes()).decode()
    contacts = json.loads((out / f"{name}-contacts.json").read_text())
    request = {"image": image, "contacts": contacts, "pixel_size_um": PIXEL_SIZE_UM}
    (out / f"{name}-grpc.json").write_text(json.dumps(request) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder to write (default here)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, Any] = {"pixel_size_um": PIXEL_SIZE_UM, "width": 640, "height": 480}
    with tempfile.TemporaryDirectory(prefix="celldepth-examples-") as tmp:
        for name in SCENES:
            folder = Path(tmp) / name
            cmd = [sys.executable, "-m", "celldepth.training.cli", *simulate_command(name, str(folder))]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            manifest[name] = write_scene(name, folder, args.out)
    grpc_request(args.out, "brightfield")
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
