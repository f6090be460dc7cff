"""training/ and benchmarks/ use the project's own modules directly: no ``try: import service.x
except ImportError`` fallbacks and no ``getattr`` / ``hasattr`` probes of such a module for a
name that may be missing. Optional third-party imports (tqdm, torch where the README promises a
path without them) stay allowed."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.test_layering import module_path

ROOT = Path(__file__).resolve().parents[2]
PROJECT = ("celldepth",)
SCANNED = ("training", "benchmarks")
IMPORT_ERRORS = {"ImportError", "ModuleNotFoundError"}


def _is_project(module: str | None) -> bool:
    return bool(module) and str(module).split(".")[0] in PROJECT


def _is_module(dotted: str) -> bool:
    """Whether ``dotted`` (e.g. celldepth.core.preprocess) names a package or module file."""
    try:
        return module_path(dotted).is_file()
    except ValueError:
        return False


def _catches_import_error(handler: ast.ExceptHandler) -> bool:
    kinds = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any(isinstance(k, ast.Name) and k.id in IMPORT_ERRORS for k in kinds)


def _imports_project(body: list[ast.stmt]) -> bool:
    for node in (n for stmt in body for n in ast.walk(stmt)):
        if isinstance(node, ast.Import) and any(_is_project(a.name) for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and node.level == 0 and _is_project(node.module):
            return True
    return False


def _module_names(tree: ast.Module) -> set[str]:
    """Local names bound to a project module anywhere in the file (``import service.x as y``,
    ``from celldepth.core import preprocess``, ``import training``)."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _is_project(a.name):
                    names.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and _is_project(node.module):
            for a in node.names:
                if _is_module(f"{node.module}.{a.name}"):
                    names.add(a.asname or a.name)
    return names


def _root_name(node: ast.expr) -> str | None:
    while isinstance(node, ast.Attribute):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def probes(source: str) -> list[str]:
    """Each self-probe in ``source`` as "line N: what"."""
    tree = ast.parse(source)
    modules = _module_names(tree)
    found = []
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Try)
            and _imports_project(node.body)
            and any(_catches_import_error(h) for h in node.handlers if h.type is not None)
        ):
            found.append(f"line {node.lineno}: ImportError fallback for a project import")
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in ("getattr", "hasattr")
            and node.args
            and _root_name(node.args[0]) in modules
        ):
            found.append(f"line {node.lineno}: {node.func.id} on project module")
    return found


def test_the_scan_finds_both_kinds_of_probe() -> None:
    bad = (
        "from celldepth.core import preprocess, uncertainty\n"
        "import celldepth.training.sim as sim\n"
        "try:\n    from celldepth.core import symmetry\n"
        "except (ValueError, ImportError):\n    pass\n"
        "v = getattr(preprocess, 'NORMALIZATION_VERSION', None)\n"
        "h = hasattr(sim.render, 'RenderConfig')\n"
    )
    assert [p.split(":")[0] for p in probes(bad)] == ["line 3", "line 7", "line 8"]
    fine = (
        "try:\n    from tqdm import tqdm\nexcept ImportError:\n    tqdm = None\n"
        "from celldepth.core.dataset import DatasetMeta\n"
        "def f(cfg, meta: DatasetMeta):\n    return getattr(cfg, 'x'), getattr(meta, 'y')\n"
    )
    assert probes(fine) == []


def test_training_and_benchmarks_do_not_probe_their_own_modules() -> None:
    found = {
        str(path.relative_to(ROOT)): hits
        for top in SCANNED
        for path in sorted((ROOT / top).rglob("*.py"))
        if (hits := probes(path.read_text(encoding="utf-8")))
    }
    assert not found, found
