"""docs/architecture.md matches the code: its layout names every package and top-level module
of service/ and training/ (and nothing that does not exist), every top-level folder of the
repository, and its import rule for training/ names exactly the service packages that
training/ imports."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from tests.test_layering import imported_modules

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
LAYOUT = DOC.split("## Code layout", 1)[1].split("```text", 1)[1].split("```", 1)[0]
ENTRY = re.compile(r"^[\w.-]+/?$")


def _entries() -> dict[str, set[str]]:
    """{top-level folder: names listed under it} of the layout block (two-space indents)."""
    out: dict[str, set[str]] = {}
    top = ""
    for line in LAYOUT.splitlines():
        if not line.strip():
            continue
        if not line.startswith(" "):
            top = line.split()[0].rstrip("/")
            out[top] = set()
        elif line.startswith("  ") and not line.startswith("   "):
            # the names: the first column, up to two spaces (descriptions follow)
            for token in re.split(r"\s{2,}", line.strip())[0].split():
                if not ENTRY.match(token) or not token.endswith(("/", ".py")):
                    break
                out[top].add(token.rstrip("/"))
    return out


def _tracked_top_folders() -> set[str]:
    files = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    return {f.split("/", 1)[0] for f in files if "/" in f and not f.startswith(".")}


def test_every_listed_name_exists() -> None:
    for top, names in _entries().items():
        assert (ROOT / top).is_dir(), f"docs/architecture.md lists {top}/, which does not exist"
        for name in names:
            assert (ROOT / top / name).exists(), f"docs/architecture.md lists {top}/{name}"


def test_every_folder_package_and_module_is_placed() -> None:
    entries = _entries()
    missing = sorted(_tracked_top_folders() - entries.keys())
    assert not missing, f"docs/architecture.md does not place {missing}"
    for top in ("service", "training"):
        for path in sorted((ROOT / top).iterdir()):
            is_package = path.is_dir() and (path / "__init__.py").is_file()
            is_module = path.suffix == ".py" and path.name != "__init__.py"
            if is_package or is_module:
                assert path.name in LAYOUT, f"docs/architecture.md does not place {top}/{path.name}"


def test_the_training_import_rule_names_what_training_imports() -> None:
    m = re.search(r"`training` imports\s+((?:`celldepth\.\w+`(?:,\s+|\s+and\s+)?)+)\s+only", DOC)
    assert m is not None, "docs/architecture.md states which service packages training imports"
    stated = set(re.findall(r"`(celldepth\.\w+)`", m.group(1)))
    actual = {
        ".".join(name.split(".")[:2])
        for path in sorted((ROOT / "training").rglob("*.py"))
        for name in imported_modules(path)
        if name.startswith("celldepth.") and not name.startswith("celldepth.training")
    }
    assert stated == actual, {"stated": sorted(stated), "imported": sorted(actual)}
