"""Build hook and package map.

The installed import package is ``celldepth``: the repository keeps its source in ``service/``
(``celldepth``: the SDK, the server, the engine, core) and ``training/``
(``celldepth.training``). The map is here because it is computed: every package found under
the two folders, so a new sub-package needs no edit. All other metadata is in pyproject.toml.

The generated gRPC code (service/api/grpc/_gen) is never committed; ``make`` generates it for
the editable install, and this hook generates it into the build folder of a wheel, so
``pip install .`` (or the SDK alone, ``pip install "celldepth[client]"``) needs no
grpcio-tools at run time. grpcio-tools is a build requirement only (pyproject.toml).
"""

import importlib.util
from pathlib import Path

from setuptools import find_namespace_packages, setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
# installed name -> source folder (relative to the repository)
ROOTS = {"celldepth": "service", "celldepth.training": "training"}


def packages() -> list[str]:
    """Every installed package name: the roots and every folder below them (data folders such
    as the viewer's count as namespace packages, so their files travel as package data)."""
    out: list[str] = []
    for name, folder in ROOTS.items():
        out.append(name)
        found = find_namespace_packages(str(HERE / folder), exclude=["*__pycache__*"])
        out.extend(f"{name}.{sub}" for sub in found)
    return out


class BuildPyWithGrpc(build_py):
    def run(self) -> None:
        super().run()
        spec = importlib.util.spec_from_file_location(
            "_celldepth_grpc_build", HERE / "service" / "api" / "grpc" / "build.py"
        )
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        module.build(Path(self.build_lib) / "celldepth" / "api" / "grpc" / "_gen")


PACKAGE_DATA = {
    "celldepth.models": ["*.onnx", "*.pt", "*.json", "*.md"],
    "celldepth.api.grpc": ["*.proto"],
    "celldepth.api.rest.viewer": ["*.html", "*.js", "*.css"],
}

setup(
    packages=packages(),
    package_dir=ROOTS,
    package_data=PACKAGE_DATA,
    cmdclass={"build_py": BuildPyWithGrpc},
)
