"""Build hook: generate the gRPC code (service/api/grpc/_gen) into every wheel.

All metadata is in pyproject.toml. The generated code is never committed; ``make`` generates
it for the editable install, and this hook generates it into the build folder of a wheel, so
``pip install .`` (or the SDK alone, ``pip install "celldepth[client]"``) needs no
grpcio-tools at run time. grpcio-tools is a build requirement only (pyproject.toml).
"""

import importlib.util
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


class BuildPyWithGrpc(build_py):
    def run(self) -> None:
        super().run()
        spec = importlib.util.spec_from_file_location(
            "_celldepth_grpc_build", HERE / "service" / "api" / "grpc" / "build.py"
        )
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        module.build(Path(self.build_lib) / "service" / "api" / "grpc" / "_gen")


setup(cmdclass={"build_py": BuildPyWithGrpc})
