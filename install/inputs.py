"""The project's locks: where each lives and what it must satisfy, read from pyproject.toml.

``python install/inputs.py NAME`` prints the top-level requirements of lock NAME (one per
line, pip's requirements format): the base dependencies, the lock's extras with the project's
references to its own extras expanded, the build-system requirements for the locks that build
the package, and pip itself for the locks that make a virtual environment.
``python install/inputs.py --file NAME`` prints the lock's file (relative to the repository).
``install/lock.sh`` compiles them, ``install/venv.sh`` installs one, ``tests/test_lock.py``
checks each against them.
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
# lock name -> its file, relative to the repository (pip-tools' naming: requirements.txt is
# what the service runs on)
FILES: dict[str, str] = {
    "dev": "requirements-dev.txt",
    "serve": "requirements.txt",
    "client": "requirements-client.txt",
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
    if sys.argv[1] == "--file":
        print(FILES[sys.argv[2]])
    else:
        print("\n".join(requirements(sys.argv[1])))
