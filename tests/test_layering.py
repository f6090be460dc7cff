"""Imports point inward: service/ never needs torch or training/, service/core is numeric only.

Static part: every ``import``/``from ... import`` in the source files (ast, so imports
inside functions count too). Dynamic part: importing service.core modules in a fresh
interpreter must not load torch.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SERVICE = ROOT / "service"
CORE = SERVICE / "core"

FORBIDDEN_IN_SERVICE = {"torch", "torchvision", "training"}
FORBIDDEN_IN_CORE = FORBIDDEN_IN_SERVICE | {
    "onnxruntime",
    "onnx",
    "fastapi",
    "grpc",
    "starlette",
    "uvicorn",
    "pydantic_settings",
}
# service.core must not reach outward into the rest of the service either.
OUTER_SERVICE_MODULES = ("service.engine", "service.api.rest", "service.api.grpc", "service.client")


def _source_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "_gen" not in p.parts)


def _module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    """Absolute names of every module a file imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{alias.name}" for alias in node.names)
    return found


def _violations(
    files: list[Path], forbidden: set[str], prefixes: tuple[str, ...] = ()
) -> list[str]:
    bad = []
    for path in files:
        for name in sorted(imported_modules(path)):
            if name.split(".")[0] in forbidden or name.startswith(prefixes):
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    return bad


def test_found_the_source_files() -> None:
    files = _source_files(CORE)
    assert CORE / "contacts.py" in files and CORE / "augment.py" in files


def test_service_never_imports_torch_or_training() -> None:
    assert _violations(_source_files(SERVICE), FORBIDDEN_IN_SERVICE) == []


def test_core_imports_only_numeric_libraries() -> None:
    bad = _violations(_source_files(CORE), FORBIDDEN_IN_CORE, OUTER_SERVICE_MODULES)
    assert bad == []


def test_the_checker_catches_violations(tmp_path: Path) -> None:
    probe = tmp_path / "service" / "core" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text(
        "import torch.nn\nfrom ..engine import Engine\nfrom . import augment\n\n"
        "def f():\n    from fastapi import X\n",
        encoding="utf-8",
    )
    names = imported_modules(probe, tmp_path)
    assert {"torch.nn", "service.engine", "service.core.augment", "fastapi"} <= names
    found = {n for n in names if n.split(".")[0] in FORBIDDEN_IN_CORE}
    assert found == {"torch.nn", "fastapi", "fastapi.X"}


@pytest.mark.timeout(120)
def test_importing_core_does_not_load_torch_or_transports() -> None:
    modules = [_module_name(p) for p in _source_files(CORE)]
    code = (
        "import importlib, json, sys\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        "heavy = ['torch', 'training', 'onnxruntime', 'fastapi', 'grpc']\n"
        "print(json.dumps(sorted(h for h in heavy if h in sys.modules)))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == []
