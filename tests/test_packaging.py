"""The distribution's dependency split: the base install is the SDK alone.

`pip install celldepth` (or ``celldepth[client]``) must not pull the server's or training's
heavy parts; the server's runtime needs no build tool (grpcio-tools generates code at build
time only). The import side of the same rule is in tests/test_layering.py.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
NOT_IN_CLIENT = {"onnxruntime", "numba", "fastapi", "uvicorn", "starlette", "torch", "scipy"}


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[\s<>=!~\[;]", r, maxsplit=1)[0].lower() for r in requirements}


def test_base_dependencies_are_the_client_sdk_only() -> None:
    base = _names(PROJECT["dependencies"])
    assert {"numpy", "httpx", "grpcio", "protobuf"} <= base
    assert not base & NOT_IN_CLIENT, base & NOT_IN_CLIENT


def test_no_build_tool_at_run_time() -> None:
    extras = PROJECT["optional-dependencies"]
    runtime = _names(PROJECT["dependencies"]) | _names(extras["serve"])
    assert "grpcio-tools" not in runtime
    assert {"onnxruntime", "fastapi", "uvicorn", "numba"} <= _names(extras["serve"])
    assert "client" in extras


def test_wheels_get_the_generated_grpc_code() -> None:
    """setup.py's build hook generates service/api/grpc/_gen into the wheel (never committed)."""
    text = (ROOT / "setup.py").read_text(encoding="utf-8")
    assert "build_py" in text and "_gen" in text
    build_requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]
    assert "grpcio-tools" in _names(build_requires["requires"])


def test_the_package_metadata_raises_no_setuptools_warning(tmp_path: Path) -> None:
    """pyproject.toml as setuptools applies it at every install: no deprecation warning
    (a TOML-table license prints a block on each build)."""
    import os
    import warnings

    from setuptools.config.pyprojecttoml import apply_configuration
    from setuptools.dist import Distribution

    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    (tmp_path / "README.md").write_text("readme")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            apply_configuration(Distribution(), "pyproject.toml")
    finally:
        os.chdir(cwd)
    assert not caught, [str(w.message)[:200] for w in caught]


def test_the_distribution_installs_celldepth_alone() -> None:
    """setup.py maps the folders to one import package: every package name starts with
    celldepth (no generic top-level `service` or `training` in site-packages)."""
    text = (ROOT / "setup.py").read_text(encoding="utf-8")
    assert "package_dir=ROOTS" in text
    namespace: dict[str, object] = {"__file__": str(ROOT / "setup.py")}
    exec(compile(text.split("\nsetup(", 1)[0], str(ROOT / "setup.py"), "exec"), namespace)
    packages = namespace["packages"]()  # type: ignore[operator]
    assert {"celldepth", "celldepth.core", "celldepth.client", "celldepth.training"} <= set(
        packages
    )
    assert all(p == "celldepth" or p.startswith("celldepth.") for p in packages), packages
    assert "celldepth.api.rest.viewer" in packages  # its files travel as package data


def test_the_sdk_is_the_package_s_front_door() -> None:
    import celldepth
    from celldepth.client import DepthClient

    assert celldepth.DepthClient is DepthClient
