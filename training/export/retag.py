"""`celldepth-train retag MODEL.onnx --out NEW.onnx`: new serving metadata, same network.

Changes only what the engine does around the network — ``version``, ``tta`` (the test-time
symmetry ensemble) and ``postprocess`` (the contact-consistency correction) — and records
where the file came from (``retagged_from``: the source's sha256, version and the keys
changed). The graph (every node and weight) must come out byte-identical to the source's;
otherwise nothing is written and the command exits 1. The output passes ``onnx.checker``.
The weights-only checkpoint ``MODEL.pt`` beside the source, if any, is copied beside the
output when it matches the model's ``weights_sha256``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
from pathlib import Path

import onnx

from celldepth.core import symmetry
from celldepth.training.config import residual_correction_arg


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", type=Path, help="exported .onnx model")
    p.add_argument("--out", type=Path, required=True, help="where to write the retagged model")
    p.add_argument("--version", help="new model version")
    p.add_argument("--tta", choices=list(symmetry.MODES), help="test-time symmetry ensemble")
    p.add_argument(
        "--residual-correction",
        type=residual_correction_arg,
        metavar="JSON",
        help="new contact-consistency correction parameters (as for export)",
    )
    p.add_argument(
        "--no-residual-correction", action="store_true", help="drop the correction entry"
    )


def retag(source: bytes, changes: dict[str, object | None]) -> onnx.ModelProto:
    """The model in ``source`` with metadata keys set (value) or removed (None).

    Raises ValueError if the result's graph differs from the source's.
    """
    model = onnx.load_from_string(source)
    before = model.graph.SerializeToString()
    props = {p.key: p.value for p in model.metadata_props}
    old_version = json.loads(props.get("version", '"0"'))
    for key, value in changes.items():
        if value is None:
            props.pop(key, None)
        else:
            props[key] = json.dumps(value)
    props["retagged_from"] = json.dumps(
        {
            "sha256": hashlib.sha256(source).hexdigest(),
            "version": old_version,
            "changed": sorted(changes),
        }
    )
    del model.metadata_props[:]
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    if model.graph.SerializeToString() != before:
        raise ValueError("graph changed while retagging")
    onnx.checker.check_model(model, full_check=True)
    return model


def run(args: argparse.Namespace) -> int:
    changes: dict[str, object | None] = {}
    if args.version is not None:
        changes["version"] = args.version
    if args.tta is not None:
        changes["tta"] = args.tta
    if args.residual_correction is not None and args.no_residual_correction:
        print(
            "retag: give --residual-correction or --no-residual-correction, not both",
            file=sys.stderr,
        )
        return 2
    if args.residual_correction is not None:
        changes["postprocess"] = {"residual_correction": args.residual_correction.to_json()}
    if args.no_residual_correction:
        changes["postprocess"] = None
    if not changes:
        print(
            "retag: nothing to change (give --version, --tta or a correction flag)", file=sys.stderr
        )
        return 2
    summary = ", ".join(f"{k}={v}" for k, v in changes.items())
    return write_retagged(args.model, args.out, changes, "retag", summary)


def write_retagged(
    source: Path, out: Path, changes: dict[str, object | None], tool: str, summary: str
) -> int:
    """Write ``source`` retagged with ``changes`` to ``out`` and copy its weights checkpoint.

    Returns the exit status: 0 written, 1 when retagging failed (nothing written). ``tool``
    prefixes the failure message; ``summary`` follows the path in the success line.
    """
    try:
        model = retag(source.read_bytes(), changes)
    except (ValueError, onnx.checker.ValidationError) as exc:
        print(f"{tool} FAILED: {exc}; nothing written", file=sys.stderr)
        return 1
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(out))
    print(f"wrote {out}: {summary}")
    copy_weights(source, out, model)
    return 0


def copy_weights(source: Path, out: Path, model: onnx.ModelProto) -> None:
    """Copy ``SOURCE.pt`` (the weights-only checkpoint) to ``OUT.pt`` when it exists and its
    sha256 is the model's ``weights_sha256``: the network is the same, so are its weights."""
    src, dst = source.with_suffix(".pt"), out.with_suffix(".pt")
    if not src.exists() or src.resolve() == dst.resolve():
        return
    props = {p.key: p.value for p in model.metadata_props}
    want = json.loads(props.get("weights_sha256", "null"))
    if hashlib.sha256(src.read_bytes()).hexdigest() != want:
        print(f"retag: {src} is not this model's weights_sha256; not copied", file=sys.stderr)
        return
    shutil.copyfile(src, dst)
    print(f"copied {src} -> {dst}")
