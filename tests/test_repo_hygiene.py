"""Tracked files speak of the project alone: no development history, no paths of a build machine.

History is text that only makes sense to whoever worked on the code: references to work periods
or tracker numbers, and words that compare the code or its figures with an earlier state of
themselves. The word for a work period is also ONNX Runtime's word for an inference context
(InferenceSession, SessionOptions, ``session.run``) and pytest's fixture scope; those uses are
allowed. Machine paths are the absolute paths of this checkout, its parent folder, the home
folder and any home-folder form; the container's own /opt and /tmp paths are allowed in docker/.
Benchmark results and documentation name no CPU model.

The patterns are built from the two vocabulary words below, so that this file, which is exempt
from its own scan because it must name what it looks for, holds no such phrase itself; the
self-tests assemble their samples the same way.
"""

from __future__ import annotations

import re
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BINARY_SUFFIXES = {".png", ".onnx", ".tif", ".tiff", ".npy", ".pt", ".jpg", ".bmp"}
# Generated code, and this file (it spells the patterns out).
EXEMPT = ("service/api/grpc/_gen/", "tests/test_repo_hygiene.py")

PERIOD = "session"  # a period of work (and ONNX Runtime's inference context)
TRACKER = "issue"  # an item of the issue tracker
HISTORY = [
    re.compile(p, re.IGNORECASE)
    for p in (
        rf"\b{PERIOD}s?[- ]?\d",
        rf"\b(this|that|each|every|previous|earlier|last|next|later|current|a) {PERIOD}s?\b",
        rf"\b{PERIOD}s? (\d|ago|before|later)",
        rf"\b{TRACKER}s?\s*#?\s*\d",
        rf"\b{TRACKER}(s)? (§|section)",
        rf"\bstage \w+ of (the )?{TRACKER}",
        r"\bwork period",
        r"\bregenerated this\b",
        r"\bpreviously\b",
        r"\bprevious (run|bench|model|version|release|revision|commit|copy|bundled|figures?)\b",
        rf"\bearlier (runs?|bench|models?|versions?|revisions?|copy|copies|figures?|{PERIOD}s?)\b",
        r"\b(older|old) (simulator|revision|code|copy|version)\b",
        r"\b(is|are) now\b",
        r"\bnow (says|uses|returns|trains|runs|the default)\b",
        r"\btoday'?s?\b",
        r"\bused to be\b",
        r"\bno longer (exists|used|needed|supported)\b",
        r"\bwe (changed|renamed|moved|removed|fixed|switched)\b",
    )
]
# The word outside these uses is history; each use is removed from a line before checking.
PERIOD_ALLOWED = re.compile(
    rf"Inference{PERIOD}|{PERIOD}Options"
    rf"|(ORT|ONNX Runtime|onnxruntime|Runtime|inference) {PERIOD}s?"
    rf"|scope\s*=\s*[\"']{PERIOD}[\"']|\b{PERIOD}\s*[.=:,)\]]|[\"']{PERIOD}\.|_{PERIOD}|{PERIOD}_"
    rf"|\({PERIOD}\b|\.{PERIOD}\b|=\s*{PERIOD}\b|`{PERIOD}`|runtime/{PERIOD}|runtime\.{PERIOD}",
    re.IGNORECASE,
)
PERIOD_WORD = re.compile(rf"\b{PERIOD}s?\b", re.IGNORECASE)


# folders every Unix machine has, which project files may name (a Dockerfile's /tmp/x): a
# checkout that lives directly in one of them does not make the folder a machine path
SYSTEM_FOLDERS = frozenset({"/tmp", "/var/tmp", "/opt", "/srv", "/usr", "/var", "/home"})


def _machine_roots() -> list[str]:
    """This machine's own absolute folders: the checkout, its parent (unless a system folder),
    the home folder."""
    roots = {ROOT, Path.home()}
    if str(ROOT.parent) not in SYSTEM_FOLDERS:
        roots.add(ROOT.parent)
    return sorted({str(r) for r in roots if len(r.parts) > 1}, key=len, reverse=True)


MACHINE_PATH = re.compile(
    "|".join(rf"(?<![\w.~-]){re.escape(r)}/[\w.]" for r in _machine_roots())
    + r"|(?<![\w.~-])/(home|Users)/\w+/"
)
TMP_OR_OPT = re.compile(r"(?<![\w.~:-])/(tmp|opt)/")
CPU_NAMES = re.compile(r"\b(EPYC|Xeon|Ryzen|Threadripper|Core\(TM\)|Intel\(R\)|AMD [A-Z]\w+)")


def tracked_text_files() -> list[Path]:
    """Git-tracked files that are text (by suffix and content), minus the exempt ones."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    paths = []
    for name in out.decode().split("\0"):
        path = ROOT / name
        if not name or name.startswith(EXEMPT) or path.suffix.lower() in BINARY_SUFFIXES:
            continue
        if path.is_file() and b"\0" not in path.read_bytes()[:4096]:
            paths.append(path)
    return paths


def history_hits(line: str) -> list[str]:
    """The history phrases in one line of text (empty when it is clean)."""
    hits = [m.group(0) for p in HISTORY for m in p.finditer(line)]
    rest = PERIOD_ALLOWED.sub(" ", line)
    hits += [f"{m.group(0)!r} (not ORT/pytest vocabulary)" for m in PERIOD_WORD.finditer(rest)]
    return hits


def path_hits(line: str, rel: str) -> list[str]:
    """Absolute machine paths in one line; /tmp and /opt are the container's own in docker/."""
    hits = [m.group(0) for m in MACHINE_PATH.finditer(line)]
    if not rel.startswith("docker/") and rel != ".gitignore":
        hits += [m.group(0) for m in TMP_OR_OPT.finditer(line)]
    return hits


def _scan(check: Callable[[str, str], list[str]]) -> list[str]:
    """``path:line: hit`` for every hit of ``check(line, relative path)`` in the tracked files."""
    found = []
    for path in tracked_text_files():
        rel = path.relative_to(ROOT).as_posix()
        for no, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            found += [f"{rel}:{no}: {h}" for h in check(line, rel)]
    return found


def test_no_development_history_in_tracked_files() -> None:
    found = _scan(lambda line, rel: history_hits(line))
    assert not found, "development history in tracked files:\n" + "\n".join(found[:50])


def test_no_machine_paths_in_tracked_files() -> None:
    found = _scan(path_hits)
    assert not found, "absolute machine paths in tracked files:\n" + "\n".join(found[:50])


def cpu_hits(line: str, rel: str) -> list[str]:
    """CPU model names in results, reports and documentation (code may parse /proc/cpuinfo)."""
    if rel.startswith(("benchmarks/results/", "reports/")) or rel.endswith(".md"):
        return [m.group(0) for m in CPU_NAMES.finditer(line)]
    return []


def test_results_name_no_machine() -> None:
    found = _scan(cpu_hits)
    assert not found, "CPU model names in results or docs:\n" + "\n".join(found[:50])


@pytest.mark.parametrize(
    "line",
    [
        f"measured in {PERIOD} 4 on the old copy",
        f"the targets of {TRACKER} 4 §2",
        f"sets were regenerated from their seeds this {PERIOD}",
        "its metadata now says tta: d4",
        f"A {PERIOD}-1 measurement",
        "on today's simulator",
        "previously bundled",
        f"the {PERIOD}'s figures",
    ],
)
def test_history_phrases_are_caught(line: str) -> None:
    assert history_hits(line)


@pytest.mark.parametrize(
    "line",
    [
        "session = ort.InferenceSession(str(path), opts)",
        'opts.add_session_config_entry("session.intra_op.allow_spinning", "0")',
        '@pytest.fixture(scope="session")',
        "One ONNX Runtime session shared by all requests",
        "got = session.run(None, feeds)[0]",
        "the jump from the previous pixel; from now on",
        "def _throughput(session: Any, feeds: dict) -> float:",
    ],
)
def test_project_vocabulary_is_allowed(line: str) -> None:
    assert not history_hits(line)


def test_machine_paths_are_caught() -> None:
    if str(ROOT.parent) not in SYSTEM_FOLDERS:
        assert path_hits(f"--data {ROOT.parent}/data/test", "reports/x.md")
    assert not path_hits("NUMBA_CACHE_DIR=/tmp/celldepth-numba", "docker/Dockerfile")
    assert path_hits(f"--out {ROOT}/runs/x", "docs/x.md")
    assert path_hits(f"cache in {Path.home()}/.cache/x", "docs/x.md")
    assert path_hits("see /home/someone/celldepth/x", "docs/x.md")
    assert path_hits(f"default={tempfile.gettempdir()}/x.onnx", "benchmarks/x.py")
    assert not path_hits("RUN python3 -m venv /opt/venv", "docker/Dockerfile")
    assert not path_hits("--data data/test --out runs/ft3", "reports/x.md")
