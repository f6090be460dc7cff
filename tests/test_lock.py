"""The locks (requirements*.txt) agree with pyproject.toml, with each other and with .venv.

pyproject.toml keeps ranges (for people who install the SDK into their own environment); the
project's own commands install the locks. These tests fail when a dependency is changed in
one and not the other: a requirement the lock does not pin, or pins outside its range; a pin
that nothing requires any more; a package at two versions in two locks; a pin without a hash;
a virtual environment made by the project's commands that holds anything but its lock.
"""

from __future__ import annotations

import importlib.util
import re
import sys
import sysconfig
from importlib import metadata
from pathlib import Path
from types import ModuleType

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
LOCKS = ("dev", "serve", "client")
PIN = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>\S+)")
HASH = re.compile(r"--hash=sha256:[0-9a-f]{64}")


def _inputs() -> ModuleType:
    spec = importlib.util.spec_from_file_location("lock_inputs", ROOT / "install/inputs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


INPUTS = _inputs()


def read_lock(text: str) -> dict[str, tuple[Version, int]]:
    """{canonical name: (version, number of sha256 hashes)} of a pip-tools lock's text.

    Raises AssertionError on a requirement line that is not an exact pin (a URL, a range).
    """
    pins: dict[str, tuple[Version, int]] = {}
    for entry in re.split(r"\n(?=\S)", text):
        first = entry.split("\n", 1)[0]
        if not first.strip() or first.startswith(("#", "-")):
            continue
        m = PIN.match(first)
        assert m is not None, f"not an exact pin: {first!r}"
        pins[canonicalize_name(m["name"])] = (Version(m["version"]), len(HASH.findall(entry)))
    return pins


PINS = {name: read_lock((ROOT / INPUTS.FILES[name]).read_text()) for name in LOCKS}


def test_read_lock_takes_pins_and_refuses_ranges() -> None:
    text = "# c\nfoo-Bar==1.2 \\\n    --hash=sha256:" + "a" * 64 + "\nbaz==2.0+cpu\n"
    assert read_lock(text) == {"foo-bar": (Version("1.2"), 1), "baz": (Version("2.0+cpu"), 0)}
    with pytest.raises(AssertionError):
        read_lock("foo>=1\n")


@pytest.mark.parametrize("lock", LOCKS)
def test_every_requirement_of_pyproject_is_pinned_within_its_range(lock: str) -> None:
    pins = PINS[lock]
    for line in INPUTS.requirements(lock):
        req = Requirement(line)
        name = canonicalize_name(req.name)
        assert name in pins, f"{INPUTS.FILES[lock]} lacks {line} (run make lock)"
        version = pins[name][0]
        assert req.specifier.contains(version, prereleases=True), (
            f"{INPUTS.FILES[lock]} pins {name}=={version}, outside {line} (run make lock)"
        )


@pytest.mark.parametrize("lock", LOCKS)
def test_every_pin_has_a_hash(lock: str) -> None:
    missing = [name for name, (_, hashes) in PINS[lock].items() if hashes == 0]
    assert not missing, f"{INPUTS.FILES[lock]}: no sha256 for {missing}"


def test_a_package_has_one_version_in_every_lock() -> None:
    dev = PINS["dev"]
    for lock in ("serve", "client"):
        assert PINS[lock].keys() <= dev.keys(), f"{lock} pins what dev does not"
        moved = {n: (v, dev[n][0]) for n, (v, _) in PINS[lock].items() if dev[n][0] != v}
        assert not moved, f"{INPUTS.FILES[lock]} differs from requirements-dev.txt: {moved}"


def test_dev_tools_are_pinned_exactly_in_pyproject() -> None:
    dev = {canonicalize_name(Requirement(r).name): r for r in INPUTS.requirements("dev")}
    for tool in ("ruff", "mypy"):
        assert "==" in dev[tool], f"pyproject.toml: {dev[tool]} must be an exact pin"


IN_PROJECT_VENV = Path(sys.prefix).resolve() == (ROOT / ".venv").resolve()


def _installed() -> dict[str, Version]:
    """The distributions of the environment's own site-packages (not a path that an imported
    package adds to sys.path, such as setuptools' vendored copies)."""
    paths = sorted({sysconfig.get_path("purelib"), sysconfig.get_path("platlib")})
    found = {
        canonicalize_name(d.metadata["Name"]): Version(d.version)
        for d in metadata.distributions(path=paths)
    }
    found.pop("celldepth", None)  # the project itself, installed editable from the checkout
    return found


def _closure(top: list[str]) -> set[str]:
    """Canonical names of ``top`` and everything they require here (markers evaluated)."""
    env = default_environment()
    todo = [Requirement(r) for r in top]
    seen: set[str] = set()
    while todo:
        req = todo.pop()
        name = canonicalize_name(req.name)
        if name in seen:
            continue
        seen.add(name)
        for line in metadata.requires(name) or []:
            sub = Requirement(line)
            if sub.marker is None or any(
                sub.marker.evaluate({**env, "extra": extra}) for extra in ("", *req.extras)
            ):
                todo.append(sub)
    return seen


@pytest.mark.skipif(not IN_PROJECT_VENV, reason="runs in the .venv that make creates")
def test_the_project_venv_holds_exactly_the_dev_lock() -> None:
    installed = _installed()
    locked = {name: version for name, (version, _) in PINS["dev"].items()}
    assert installed == locked, {
        "not locked": sorted(installed.keys() - locked.keys()),
        "not installed": sorted(locked.keys() - installed.keys()),
        "other version": sorted(
            n for n in installed.keys() & locked.keys() if installed[n] != locked[n]
        ),
    }


@pytest.mark.skipif(not IN_PROJECT_VENV, reason="needs every locked package's metadata")
@pytest.mark.parametrize("lock", LOCKS)
def test_every_pin_is_required_by_pyproject(lock: str) -> None:
    """No stale pin: the lock is the dependency closure of its pyproject requirements."""
    needed = _closure(INPUTS.requirements(lock))
    stale = sorted(PINS[lock].keys() - needed)
    unlocked = sorted(needed - PINS[lock].keys())
    assert not stale and not unlocked, {"stale": stale, "unlocked": unlocked}
