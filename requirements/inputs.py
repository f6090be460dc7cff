"""What each lock in requirements/ must satisfy, read from pyproject.toml alone.

``python requirements/inputs.py NAME`` prints the top-level requirements of lock NAME (one per
line, pip's requirements format): the base dependencies, the lock's extras with the project's
references to its own extras expanded, the build-system requirements for the locks that build
the package, and pip itself for the locks that make a virtual environment. ``requirements/lock.sh``
compiles them; ``tests/test_lock.py`` checks each lock against them.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# lock name -> (extras, builds the package and makes a venv)
LOCKS: dict[str, tuple[tuple[str, ...], bool]] = {
    "dev": (("serve", "train", "dev", "tools"), True),
    "serve": (("serve", "tools"), True),
    "client": ((), False),
}
_SELF = re.compile(r"^celldepth\[(?P<extras>[^\]]+)\]\s*$")


def _expand(extra: str, table: dict[str, list[str]], seen: set[str]) -> list[str]:
    """The requirements of ``extra``, with ``celldepth[other]`` replaced by other's list."""
    if extra in seen:
        return []
    seen.add(extra)
    out: list[str] = []
    for req in table[extra]:
        m = _SELF.match(req)
        if m is None:
            out.append(req)
            continue
        for other in m.group("extras").split(","):
            out.extend(_expand(other.strip(), table, seen))
    return out


def requirements(name: str, pyproject: Path = ROOT / "pyproject.toml") -> list[str]:
    """The top-level requirements of lock ``name`` (``dev``, ``serve`` or ``client``).

    Raises KeyError for an unknown lock name.
    """
    extras, builds = LOCKS[name]
    doc = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    project = doc["project"]
    table: dict[str, list[str]] = project.get("optional-dependencies", {})
    reqs = list(project["dependencies"])
    seen: set[str] = set()
    for extra in extras:
        reqs.extend(_expand(extra, table, seen))
    if builds:
        reqs.extend(doc["build-system"]["requires"])
        reqs.append("pip")
    return list(dict.fromkeys(reqs))


if __name__ == "__main__":
    print("\n".join(requirements(sys.argv[1])))
