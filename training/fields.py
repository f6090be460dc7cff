"""Typed stage configs on the command line: flags derived from a dataclass's fields, and back.

A field ``name_with_parts`` becomes the flag ``--name-with-parts``. Its annotation gives the
argparse type: ``bool`` a ``--name / --no-name`` pair, ``list[T]`` one or more T (``nargs`` in
the field's metadata overrides), ``T | None`` a T. The field's ``metadata`` may hold ``help``,
``choices``, ``metavar`` and ``aliases`` (further option strings). :func:`add_flags` leaves
every flag's default None ("not given", so a config file's value survives a flag left out)
unless asked for the dataclass defaults; the help text shows the dataclass default either way
(a None default is for the help text to explain).
:func:`config_argv` is the reverse: the flags that rebuild a config from the defaults, for the
equivalent command line a provenance record keeps.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T")


def about(help: str = "", **meta: object) -> dict[str, object]:
    """A field's flag metadata: ``help`` and any of ``choices``, ``metavar``, ``nargs``,
    ``aliases``. A list field is ``field(default_factory=…, metadata=about(…))``."""
    return {"help": help, **meta}


def setting(default: T, help: str = "", **meta: object) -> T:
    """A dataclass field with an immutable ``default`` and its flag metadata (:func:`about`)."""
    return dataclasses.field(default=default, metadata=about(help, **meta))


def required(help: str = "", **meta: object) -> Any:
    """A dataclass field without a default (a required flag) with flag metadata."""
    return dataclasses.field(metadata=about(help, **meta))


@dataclasses.dataclass(frozen=True)
class Kind:
    """What a field's annotation says: the element type, a list of them, None allowed."""

    base: type
    many: bool = False
    optional: bool = False


def kinds(cls: type) -> dict[str, Kind]:
    """{field name: Kind} of the dataclass ``cls`` (annotations resolved)."""
    hints = typing.get_type_hints(cls)
    return {f.name: _kind(hints[f.name]) for f in dataclasses.fields(cls)}


def _kind(tp: Any) -> Kind:
    optional = False
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(rest) < len(typing.get_args(tp))
        (tp,) = rest  # one type besides None
    if typing.get_origin(tp) is list:
        (elem,) = typing.get_args(tp)
        return Kind(elem, True, optional)
    return Kind(tp, False, optional)


def defaults(cls: type) -> dict[str, Any]:
    """{field name: default} of the dataclass ``cls``; MISSING for a required field."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = f.default
    return out


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_flags(
    p: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    skip: Iterable[str] = (),
    with_defaults: bool = False,
) -> None:
    """One flag per field of ``cls`` (module docstring); a field without a default is a
    required flag. ``with_defaults``: the flags default to the dataclass defaults, else None."""
    base = defaults(cls)
    kind = kinds(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        default = base[f.name]
        required = default is dataclasses.MISSING
        shown = "" if required or default is None else f" (default: {_shown(default)})"
        kw: dict[str, Any] = {
            "dest": f.name,
            "default": default if with_defaults and not required else None,
            "help": (f.metadata.get("help", "") + shown).strip().replace("%", "%%"),
        }
        names = [flag(f.name), *f.metadata.get("aliases", ())]
        k = kind[f.name]
        if k.base is bool and not k.many:
            p.add_argument(*names, action=argparse.BooleanOptionalAction, **kw)
            continue
        if k.many:
            kw["nargs"] = f.metadata.get("nargs", "+")
        for key in ("choices", "metavar"):
            if key in f.metadata:
                kw[key] = f.metadata[key]
        p.add_argument(*names, type=k.base, required=required, **kw)


def _shown(value: object) -> str:
    return " ".join(map(str, value)) if isinstance(value, list) else str(value)


def given(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The fields of ``cls`` that the command line set (not None), by name."""
    names = [f.name for f in dataclasses.fields(cls)]
    return {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}


def coerce(cls: type, values: Mapping[str, Any], where: str) -> dict[str, Any]:
    """``values`` (from YAML or JSON) converted as the flags would convert them: a scalar for a
    list field becomes a list of one, every item the field's type. ValueError naming ``where``
    and the keys that are no field of ``cls``."""
    kind = kinds(cls)
    unknown = sorted(set(values) - set(kind))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}")
    return {k: _coerce(kind[k], v) for k, v in values.items()}


def _coerce(kind: Kind, value: object) -> object:
    if value is None:
        return None
    if kind.many:
        items = value if isinstance(value, list | tuple) else [value]
        return [kind.base(v) for v in items]
    return value if kind.base is bool else kind.base(value)


def config_argv(cfg: DataclassInstance, *, skip: Iterable[str] = ()) -> list[str]:
    """The flags that turn the defaults into ``cfg``: one per field that differs from its
    default (in field order; a ``to_json`` value as its JSON)."""
    base = defaults(type(cfg))
    argv: list[str] = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if f.name in skip or value is None or value == base[f.name]:
            continue
        name = flag(f.name)
        if isinstance(value, bool):
            argv.append(name if value else "--no-" + name[2:])
        elif isinstance(value, list | tuple):
            argv += [name, *map(_text, value)]
        else:
            argv += [name, _text(value)]
    return argv


def _text(value: object) -> str:
    if hasattr(value, "to_json"):
        return json.dumps(value.to_json())
    return str(value)


def as_dict(cfg: DataclassInstance) -> dict[str, Any]:
    """``cfg`` as a JSON-ready dict (paths as strings, ``to_json`` values as their JSON)."""
    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        out[f.name] = _plain(value.to_json() if hasattr(value, "to_json") else value)
    return out


def _plain(value: object) -> object:
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if value is None or isinstance(value, bool | int | float | str | dict):
        return value
    return str(value)


def options_argv(
    p: argparse.ArgumentParser, args: argparse.Namespace, flags: Mapping[str, str] | None = None
) -> list[str]:
    """The options of ``args`` whose value is not the parser's default, as command-line words
    (``flags``: the option of a dest not spelled ``--dest-with-dashes``), for a script's
    equivalent command line. The parser must parse an empty command line."""
    base = vars(p.parse_args([]))
    out: list[str] = []
    for dest, value in vars(args).items():
        if dest in base and value != base[dest]:
            values = value if isinstance(value, list | tuple) else [value]
            out += [(flags or {}).get(dest, flag(dest)), *map(str, values)]
    return out
