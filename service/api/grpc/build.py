"""Generate the gRPC code of proto/celldepth/v1/celldepth.proto into service/api/grpc/_gen/.

Run at install (``make`` runs ``python -m celldepth.api.grpc.build``); ``load()`` imports the
generated modules and regenerates them on the fly when missing (needs grpcio-tools). The
generated ``celldepth_pb2_grpc`` is rewritten to import its sibling relatively, so the folder
is a plain package; the descriptor keeps the file name ``celldepth/v1/celldepth.proto``.
"""

from __future__ import annotations

import importlib
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

HERE = Path(__file__).resolve().parent
GEN = HERE / "_gen"
PROTO_NAME = "celldepth/v1/celldepth.proto"
PACKAGE = "celldepth.api.grpc._gen"


def proto_root() -> Path:
    """proto/ of the source tree, or the copy packaged next to this file."""
    for root in (HERE.parents[2] / "proto", HERE / "proto"):
        if (root / PROTO_NAME).is_file():
            return root
    raise FileNotFoundError(f"{PROTO_NAME} not found under proto/")


def build(out: Path = GEN) -> Path:
    """Run protoc (grpc_tools) and write celldepth_pb2{,_grpc}.py(i) + __init__.py into out."""
    from grpc_tools import protoc

    root = proto_root()
    include = Path(protoc.__file__).resolve().parent / "_proto"
    with tempfile.TemporaryDirectory() as tmp:
        args = [
            "protoc",
            f"-I{root}",
            f"-I{include}",
            f"--python_out={tmp}",
            f"--pyi_out={tmp}",
            f"--grpc_python_out={tmp}",
            str(root / PROTO_NAME),
        ]
        if protoc.main(args) != 0:
            raise RuntimeError(f"protoc failed on {root / PROTO_NAME}")
        out.mkdir(parents=True, exist_ok=True)
        for produced in (Path(tmp) / "celldepth" / "v1").iterdir():
            text = produced.read_text()
            text = text.replace(
                "from celldepth.v1 import celldepth_pb2", "from . import celldepth_pb2"
            )
            (out / produced.name).write_text(text)
    (out / "__init__.py").write_text('"""Generated from proto/celldepth/v1/celldepth.proto."""\n')
    return out


def load() -> tuple[ModuleType, ModuleType]:
    """(celldepth_pb2, celldepth_pb2_grpc), generating them first if they are missing."""
    try:
        pb2 = importlib.import_module(f"{PACKAGE}.celldepth_pb2")
        pb2_grpc = importlib.import_module(f"{PACKAGE}.celldepth_pb2_grpc")
        return pb2, pb2_grpc
    except ImportError:
        pass
    try:
        build(GEN)
    except OSError:  # read-only install: generate into a temp folder and import from there
        tmp = Path(tempfile.mkdtemp(prefix="celldepth-grpc-"))
        build(tmp / "_gen")
        sys.modules.pop(PACKAGE, None)
        importlib.import_module("celldepth.api.grpc").__path__.append(str(tmp))
    importlib.invalidate_caches()
    return (
        importlib.import_module(f"{PACKAGE}.celldepth_pb2"),
        importlib.import_module(f"{PACKAGE}.celldepth_pb2_grpc"),
    )


def clean() -> None:
    shutil.rmtree(GEN, ignore_errors=True)


if __name__ == "__main__":
    print(f"generated {build()}")
