"""Imports point inward: service/ never needs torch or training/, service/core is numeric only,
the client SDK installs alone, and no project modules import each other in a cycle.

Static part: every ``import``/``from ... import`` in the source files (ast, so imports
inside functions and under ``TYPE_CHECKING`` count too). Dynamic part: importing celldepth.core
modules, or celldepth.client, in a fresh interpreter must not load what they must not need.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SERVICE = ROOT / "service"
CORE = SERVICE / "core"

# module names and their sub-modules (a name matches itself and every NAME.x below it)
FORBIDDEN_IN_SERVICE = {"torch", "torchvision", "training", "celldepth.training"}
FORBIDDEN_IN_CORE = FORBIDDEN_IN_SERVICE | {
    "onnxruntime",
    "onnx",
    "fastapi",
    "grpc",
    "starlette",
    "uvicorn",
    "pydantic_settings",
}
# celldepth.core must not reach outward into the rest of the service either.
OUTER_SERVICE_MODULES = (
    "celldepth.engine",
    "celldepth.api.rest",
    "celldepth.api.grpc",
    "celldepth.client",
)
# the SDK (`pip install celldepth[client]`): no server, no model runtime, no JIT compiler
FORBIDDEN_IN_CLIENT = FORBIDDEN_IN_SERVICE | {
    "onnxruntime",
    "onnx",
    "numba",
    "fastapi",
    "starlette",
    "uvicorn",
    "pydantic_settings",
}
PROJECT_ROOTS = ("service", "training")
# the installed name of each source folder (setup.py: package_dir)
INSTALLED = {"service": "celldepth", "training": "celldepth.training"}


def _source_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "_gen" not in p.parts)


def _module_name(path: Path, root: Path = ROOT) -> str:
    """The installed module name of a source file: service/core/x.py is celldepth.core.x,
    training/loop/y.py celldepth.training.loop.y (INSTALLED)."""
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    if parts and parts[0] in INSTALLED:
        parts = [*INSTALLED[parts[0]].split("."), *parts[1:]]
    return ".".join(parts)


def module_path(name: str, root: Path = ROOT) -> Path:
    """The source file of an installed module name (:func:`_module_name`'s inverse)."""
    parts = name.split(".")
    for folder, installed in sorted(INSTALLED.items(), key=lambda kv: -len(kv[1])):
        head = installed.split(".")
        if parts[: len(head)] == head:
            base = root.joinpath(folder, *parts[len(head) :])
            return (
                base.with_suffix(".py")
                if base.with_suffix(".py").is_file()
                else base / "__init__.py"
            )
    raise ValueError(f"{name} is not a module of the project")


def _matches(name: str, forbidden: set[str]) -> bool:
    return any(name == f or name.startswith(f + ".") for f in forbidden)


def _import_nodes(path: Path, root: Path) -> Iterator[tuple[ast.Import | ast.ImportFrom, str]]:
    """Every import statement of a file, with the absolute module a ``from`` import names
    (relative levels resolved against the file's package; "" for a plain ``import``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield node, ""
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                yield node, ".".join([*base, node.module] if node.module else base)
            else:
                yield node, node.module or ""


def imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    """Absolute names of every module a file imports (relative imports resolved)."""
    found: set[str] = set()
    for node, name in _import_nodes(path, root):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        else:
            found.add(name)
            found.update(f"{name}.{alias.name}" for alias in node.names)
    return found


def _violations(
    files: list[Path], forbidden: set[str], prefixes: tuple[str, ...] = ()
) -> list[str]:
    bad = []
    for path in files:
        for name in sorted(imported_modules(path)):
            if _matches(name, forbidden) or name.startswith(prefixes):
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
    assert {"torch.nn", "celldepth.engine", "celldepth.core.augment", "fastapi"} <= names
    found = {n for n in names if _matches(n, FORBIDDEN_IN_CORE)}
    assert found == {"torch.nn", "fastapi", "fastapi.X"}


@pytest.mark.timeout(120)
def test_importing_core_does_not_load_torch_or_transports() -> None:
    modules = [_module_name(p) for p in _source_files(CORE)]
    imports = f"import importlib\nfor m in {modules!r}:\n    importlib.import_module(m)\n"
    assert (
        _loaded_in_fresh_interpreter(
            imports, ["torch", "celldepth.training", "onnxruntime", "fastapi", "grpc"]
        )
        == []
    )


def import_targets(path: Path, modules: set[str], root: Path = ROOT) -> set[str]:
    """The project modules a file imports, each import naming its deepest module:
    ``from a.b import c`` is a.b.c when that is a module (a.b runs only as its parent
    package), else a.b; ``import a.b.c`` is the longest prefix that is a module."""
    found: set[str] = set()
    for node, name in _import_nodes(path, root):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                prefixes = [".".join(parts[:k]) for k in range(len(parts), 0, -1)]
                found.update([m for m in prefixes if m in modules][:1])
        else:
            for alias in node.names:
                sub = f"{name}.{alias.name}"
                found.add(sub if sub in modules else name)
    return found & modules


def project_graph() -> dict[str, set[str]]:
    """{module: the project modules it imports} over service/ and training/ (_gen excluded)."""
    files = {_module_name(p): p for r in PROJECT_ROOTS for p in _source_files(ROOT / r)}
    names = set(files)
    return {m: import_targets(p, names) - {m} for m, p in files.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles_among_project_modules() -> None:
    graph = project_graph()
    assert "celldepth.training.loop.train" in graph and "celldepth.engine" in graph
    assert cycles(graph) == []


def test_import_targets_name_the_deepest_module(tmp_path: Path) -> None:
    pkg = tmp_path / "service" / "core"
    pkg.mkdir(parents=True)
    probe = pkg / "probe.py"
    probe.write_text(
        "from celldepth.core import augment, CONSTANT\nimport celldepth.core.errors.FieldError\n"
        "def f():\n    from . import planner\n",
        encoding="utf-8",
    )
    modules = {
        "celldepth.core",
        "celldepth.core.augment",
        "celldepth.core.errors",
        "celldepth.core.planner",
    }
    assert import_targets(probe, modules, tmp_path) == modules


def test_the_cycle_finder_finds_cycles() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}, "f": {"g"}, "g": {"f"}}
    assert sorted(cycles(graph)) == [["a", "b", "c"], ["f", "g"]]


def _closure(graph: dict[str, set[str]], start: list[str]) -> set[str]:
    seen, todo = set(start), list(start)
    while todo:
        for n in graph.get(todo.pop(), ()):
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def test_client_imports_nothing_of_the_server_or_the_model_runtime() -> None:
    """Every project module the SDK can reach (imports inside functions included) imports none
    of onnxruntime, numba, fastapi, starlette, uvicorn, torch, training."""
    graph = project_graph()
    client = [m for m in graph if m == "celldepth.client" or m.startswith("celldepth.client.")]
    reach = _closure(graph, client)
    assert "celldepth.core.errors" in reach  # the client's one core module: plain exceptions
    files = [module_path(m) for m in sorted(reach)]
    assert _violations(files, FORBIDDEN_IN_CLIENT) == []


@pytest.mark.timeout(120)
def test_importing_the_client_loads_no_server_or_model_runtime() -> None:
    imports = "import celldepth.client, celldepth.client.cli_complete, celldepth.client.cli_plan\n"
    heavy = ["onnxruntime", "numba", "fastapi", "starlette", "uvicorn", "torch"]
    assert _loaded_in_fresh_interpreter(imports, heavy) == []


def _loaded_in_fresh_interpreter(imports: str, heavy: list[str]) -> list[str]:
    """Which of ``heavy`` a fresh interpreter has in sys.modules after running ``imports``."""
    code = (
        imports
        + f"import json, sys\nprint(json.dumps(sorted(h for h in {heavy!r} if h in sys.modules)))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    return list(json.loads(result.stdout.strip().splitlines()[-1]))


def test_module_names_are_the_installed_ones() -> None:
    assert _module_name(ROOT / "service/core/contacts.py") == "celldepth.core.contacts"
    assert _module_name(ROOT / "training/loop/trainer.py") == "celldepth.training.loop.trainer"
    assert module_path("celldepth.training.loop") == ROOT / "training/loop/__init__.py"
    assert module_path("celldepth.core.contacts") == ROOT / "service/core/contacts.py"


def test_no_module_imports_the_source_folders_by_name() -> None:
    """Only the installed name exists: `import service` or `from training.x import` would load
    a second copy of a module beside celldepth's."""
    roots = [ROOT / r for r in ("service", "training", "benchmarks", "tests", "examples")]
    bad = []
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            if "_gen" in path.parts:
                continue
            for node, name in _import_nodes(path, ROOT):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [name]
                top = {n.split(".")[0] for n in names if n and node.col_offset >= 0}
                if not isinstance(node, ast.ImportFrom) or not node.level:
                    bad += [f"{path.relative_to(ROOT)}: {n}" for n in top & {"service", "training"}]
    assert bad == []
