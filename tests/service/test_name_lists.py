"""Every name list a request or an answer uses has one home, where its names are implemented:

- methods: celldepth.engine_inputs.METHODS (``auto``, ``network`` and
  celldepth.core.baselines.FILLS),
- test-time ensembles: celldepth.core.symmetry.MODES,
- plan strategies: celldepth.engine_inputs.STRATEGIES (celldepth.core.planner.STRATEGIES and
  planner_next.STRATEGY),
- uncertainty sources: celldepth.core.uncertainty.SOURCES; warning codes:
celldepth.core.warnings.KINDS.

The OpenAPI schema, the settings and the SDK's ``--tta`` choices derive from these. Prose that
spells a list out (the proto's comments, docs/api.md, README.md, the SDK's help texts, which
cannot import the server's registries) is held to them here.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from celldepth.api.rest.app import create_app
from celldepth.core import baselines, planner, planner_next, symmetry, uncertainty, warnings
from celldepth.engine import Engine
from celldepth.engine_inputs import CLASSICAL, METHODS, STRATEGIES
from celldepth.settings import TTA_CHOICES, Settings
from tests.service.conftest import make_settings

ROOT = Path(__file__).resolve().parents[2]
PROTO = (ROOT / "proto" / "celldepth" / "v1" / "celldepth.proto").read_text(encoding="utf-8")
MODES = list(symmetry.MODES)


def _flat(text: str) -> str:
    return " ".join(text.split())


def _listed(text: str) -> list[str]:
    """The names of a prose list: ``a (default), b, c or d`` or ``what: a, b; more`` or
    ``a|b|c``; parentheses and quotes dropped."""
    text = re.sub(r"\([^)]*\)", "", text.split(";")[0]).split(":")[-1].replace('"', "")
    return [n.strip() for n in re.split(r",|\bor\b|\|", text) if n.strip()]


def _ticked(text: str) -> list[str]:
    return re.findall(r"`([^`]+)`", text)


def test_the_homes_agree_with_each_other() -> None:
    assert list(METHODS) == ["auto", "network", *baselines.FILLS]
    assert list(CLASSICAL) == list(baselines.FILLS)
    assert list(STRATEGIES) == [*planner.STRATEGIES, planner_next.STRATEGY]
    assert list(TTA_CHOICES) == ["model", *MODES]


# -- derived: the OpenAPI schema, the settings, the SDK's CLI ---------------------------------
@pytest.fixture(scope="module")
def spec() -> dict[str, Any]:
    engine = Engine(make_settings())
    try:
        return create_app(engine).openapi()
    finally:
        engine.shutdown(1.0)


def _json_enum(spec: dict[str, Any], model: str, field: str) -> list[str]:
    prop = spec["components"]["schemas"][model]["properties"][field]
    branches = prop.get("anyOf", [prop])
    enums = [b["enum"] for b in branches if "enum" in b]
    assert len(enums) == 1 and all(b.get("type") in ("string", "null") for b in branches)
    return list(enums[0])


def _form_enum(spec: dict[str, Any], path: str, field: str) -> list[str]:
    body = spec["paths"][path]["post"]["requestBody"]["content"]["multipart/form-data"]
    return list(body["schema"]["properties"][field]["enum"])


def test_openapi_enums_are_the_registries(spec: dict[str, Any]) -> None:
    for field, names in (("method", METHODS), ("tta", MODES)):
        assert _json_enum(spec, "CompleteJSONRequest", field) == list(names)
        assert _form_enum(spec, "/v1/complete", field) == list(names)
    assert _json_enum(spec, "PlanJSONRequest", "strategy") == list(STRATEGIES)
    assert _form_enum(spec, "/v1/plan", "strategy") == list(STRATEGIES)
    sources = _json_enum(spec, "CompleteResponse", "uncertainty_source")
    assert sources == list(uncertainty.SOURCES)


def test_the_tta_setting_takes_exactly_the_modes_and_model() -> None:
    extra = Settings.model_fields["tta"].json_schema_extra
    assert isinstance(extra, dict) and extra["enum"] == ["model", *MODES]
    assert [make_settings(tta=m).tta for m in TTA_CHOICES] == list(TTA_CHOICES)
    for bad in ("rot45", "D4", " d4", ""):
        with pytest.raises(ValidationError, match="tta"):
            make_settings(tta=bad)
    description = Settings.model_fields["tta"].description or ""
    assert "none/hflip/flip4/d4 = 1/2/4/8 passes" in description


def _parser(add: Any) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    add(parser)
    return parser


def _action(parser: argparse.ArgumentParser, dest: str) -> argparse.Action:
    return next(a for a in parser._actions if a.dest == dest)


def test_the_sdk_cli_lists_the_registries() -> None:
    from celldepth.client import cli_complete, cli_plan

    complete = _parser(cli_complete.add_arguments)
    assert list(_action(complete, "tta").choices or []) == MODES
    assert _listed(_action(complete, "method").help or "") == list(METHODS)
    plan = _parser(cli_plan.add_arguments)
    assert _listed(_action(plan, "strategy").help or "") == list(planner.STRATEGIES)
    assert _action(plan, "next").option_strings == ["--next"]  # strategy next's own flag


# -- held to them: the proto's comments and the docs ------------------------------------------
def _proto_comment(message: str, field: str, before: bool = False) -> str:
    """The comment of ``field`` in ``message``: on its line, or (``before``) the lines above."""
    body = re.search(rf"^message {message} \{{\n(.*?)^\}}", PROTO, re.M | re.S)
    assert body is not None, message
    lines = body.group(1).splitlines()
    at = next(i for i, line in enumerate(lines) if re.search(rf"\b{field} = \d+;", line))
    if not before:
        return lines[at].partition("//")[2]
    above: list[str] = []
    for line in reversed(lines[:at]):
        if not line.strip().startswith("//"):
            break
        above.insert(0, line.strip().removeprefix("//"))
    return " ".join(above)


@pytest.mark.parametrize(
    ("message", "field", "names"),
    [
        ("CompleteRequest", "method", METHODS),
        ("CompleteRequest", "tta", MODES),
        ("PlanRequest", "strategy", STRATEGIES),
        ("CompleteResponse", "uncertainty_source", uncertainty.SOURCES),
    ],
)
def test_the_proto_comments_list_the_registries(
    message: str, field: str, names: Iterable[str]
) -> None:
    assert _listed(_proto_comment(message, field)) == list(names)


def test_the_proto_lists_every_warning_code() -> None:
    assert _listed(_proto_comment("Warning", "code", before=True)) == list(warnings.KINDS)


@pytest.mark.parametrize("doc", ["docs/api.md", "README.md"])
def test_the_docs_list_the_methods_and_modes(doc: str) -> None:
    text = _flat((ROOT / doc).read_text(encoding="utf-8"))
    method = re.search(r"`method` \(([^)]*)\)", text)
    tta = re.search(r"`tta` \(([^)]*)\)", text)
    assert method is not None and tta is not None, doc
    assert _ticked(method.group(1)) == list(METHODS)
    assert _ticked(tta.group(1)) == MODES


def test_docs_api_lists_the_strategies_and_sources() -> None:
    text = _flat((ROOT / "docs" / "api.md").read_text(encoding="utf-8"))
    by = re.search(r"by strategy (.*?) \(\[definitions", text)
    assert by is not None and _ticked(by.group(1)) == list(planner.STRATEGIES)
    assert f"`strategy={planner_next.STRATEGY}`" in text
    synopsis = re.search(r"\[--strategy ([\w|]+)\]", text)
    assert synopsis is not None and synopsis.group(1).split("|") == list(planner.STRATEGIES)
    sources = re.search(r"`uncertainty_source` \(([^)]*)\)", text)
    assert sources is not None and _ticked(sources.group(1)) == list(uncertainty.SOURCES)
