"""No function in celldepth.core hides the rig's scale in a default.

A pixel size (µm/px) or tip diameter (µm) always comes from the caller (the request, the model
card, the dataset), which may name celldepth.core.dataset's DEFAULT_* constant; a forgotten
argument is then a TypeError, not an image silently segmented at 0.293 µm/px. Records
(dataclass fields) may default to the named constant only.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import celldepth.core
from celldepth.core import dataset

SCALE = re.compile(r"^(?:\w+_)?pixel(?:_size)?(?:_um)?$|^px(?:_um)?$|^tip(?:_diameter)?(?:_um)?$")
NAMED = (dataset.DEFAULT_PIXEL_SIZE_UM, dataset.DEFAULT_TIP_DIAMETER_UM)
CORE = Path(celldepth.core.__file__).parent


def _functions() -> Iterator[tuple[str, Callable[..., Any], type | None]]:
    """(qualified name, function, owning class or None) of everything celldepth.core defines."""
    for info in pkgutil.walk_packages(celldepth.core.__path__, "celldepth.core."):
        module = importlib.import_module(info.name)
        for obj in vars(module).values():
            if getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isfunction(obj):
                yield f"{module.__name__}.{obj.__qualname__}", obj, None
            elif inspect.isclass(obj):
                for attr in vars(obj).values():
                    fn = inspect.unwrap(getattr(attr, "__func__", attr))
                    if inspect.isfunction(fn):
                        yield f"{module.__name__}.{fn.__qualname__}", fn, obj


def _bad_default(default: Any, owner: type | None, name: str) -> bool:
    if default is inspect.Parameter.empty or default is None:
        return False
    record = owner is not None and dataclasses.is_dataclass(owner) and name == "__init__"
    return not (record and any(default is constant for constant in NAMED))


def test_no_scale_parameter_of_a_core_function_has_a_default() -> None:
    seen, offenders = set(), []
    for qualname, fn, owner in _functions():
        for param in inspect.signature(fn).parameters.values():
            if SCALE.match(param.name):
                seen.add(qualname)
                if _bad_default(param.default, owner, fn.__name__):
                    offenders.append(f"{qualname}({param.name}={param.default!r})")
    assert offenders == [], "pass the scale in, or name the DEFAULT_* constant at the call"
    must_see = ("segment.segment_cells", "baselines.fill", "planner.plan", "augment.local_spread")
    assert {f"celldepth.core.{name}" for name in must_see} <= seen  # the scan is not empty


def _literal(node: ast.expr | None) -> bool:
    if isinstance(node, ast.UnaryOp):
        node = node.operand
    return isinstance(node, ast.Constant) and isinstance(node.value, int | float)


def _source_offenders(path: Path) -> Iterator[str]:
    """Numeric literal defaults of scale parameters and fields, nested functions included."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            a = node.args
            positional = [*a.posonlyargs, *a.args]
            pairs = [*zip(positional[len(positional) - len(a.defaults) :], a.defaults, strict=True)]
            pairs += [*zip(a.kwonlyargs, a.kw_defaults, strict=True)]
            for arg, default in pairs:
                if SCALE.match(arg.arg) and _literal(default):
                    yield f"{path.name}:{node.lineno} {arg.arg}"
        elif isinstance(node, ast.ClassDef):
            fields = [i for i in node.body if isinstance(i, ast.AnnAssign)]
            for item in fields:
                name = item.target.id if isinstance(item.target, ast.Name) else ""
                if SCALE.match(name) and _literal(item.value):
                    yield f"{path.name}:{item.lineno} {name}"


def test_no_numeric_scale_default_in_core_source() -> None:
    offenders = [hit for path in sorted(CORE.rglob("*.py")) for hit in _source_offenders(path)]
    assert offenders == []
