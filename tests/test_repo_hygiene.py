"""Tracked files speak of the project alone: no development history, no paths of a build machine.

History words are phrases that only make sense to whoever worked on the code ("in session 4",
"issue 3 §2", "previously", "regenerated this session"); "session" is allowed only in ONNX
Runtime's vocabulary (InferenceSession, SessionOptions, an ORT session, ``session.run``) and
pytest's (``scope="session"``). Machine paths are absolute paths of a work tree or a home
folder; the container's own paths (/opt/venv, /tmp inside the image) are allowed in docker/.
Benchmark results name no CPU model.
"""

from __future__ import annotations

import re
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BINARY_SUFFIXES = {".png", ".onnx", ".tif", ".tiff", ".npy", ".pt", ".jpg", ".bmp"}
# Generated code and this file (which spells the patterns out).
EXEMPT = ("service/api/grpc/_gen/", "tests/test_repo_hygiene.py")

HISTORY = [
    re.compile(p, re.IGNORECASE)
    for p in (
        r"\bsessions?[- ]?\d",  # "session 4", "session-1"
        r"\b(this|that|each|every|previous|earlier|last|next|later|current|a) sessions?\b",
        r"\bsessions? (\d|ago|before|later)",
        r"\bissues?\s*#?\s*\d",  # "issue 4", "issue #12"
        r"\bissue(s)? (§|section)",
        r"\bstage \w+ of (the )?issue",
        r"\bwork period",
        r"\bregenerated this\b",
        r"\bpreviously\b",
        r"\bprevious (run|bench|model|version|release|revision|commit|copy|bundled|figures?)\b",
        r"\bearlier (runs?|bench|models?|versions?|revisions?|copy|copies|figures?|sessions?)\b",
        r"\b(older|old) (simulator|revision|code|copy|version)\b",
        r"\b(is|are) now\b",
        r"\bnow (says|uses|returns|trains|runs|the default)\b",
        r"\btoday'?s?\b",
        r"\bused to be\b",
        r"\bno longer (exists|used|needed|supported)\b",
        r"\bwe (changed|renamed|moved|removed|fixed|switched)\b",
    )
]
# "session" outside these is history; each pattern is removed from a line before checking.
SESSION_ALLOWED = re.compile(
    r"InferenceSession|SessionOptions|(ORT|ONNX Runtime|onnxruntime|Runtime|inference) sessions?"
    r"|scope\s*=\s*[\"']session[\"']|\bsession\s*[.=:,)\]]|[\"']session\.|_session|session_"
    r"|\(session\b|\.session\b|=\s*session\b|`session`|runtime/session|runtime\.session",
    re.IGNORECASE,
)
SESSION = re.compile(r"\bsessions?\b", re.IGNORECASE)
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(work|home|root|Users|mnt/data)/\w")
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
    rest = SESSION_ALLOWED.sub(" ", line)
    hits += [f"{m.group(0)!r} (not ORT/pytest vocabulary)" for m in SESSION.finditer(rest)]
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
        "measured in session 4 on the old copy",
        "the targets of issue 4 §2",
        "sets were regenerated from their seeds this session",
        "its metadata now says tta: d4",
        "A session-1 measurement",
        "on today's simulator",
        "previously bundled",
        "the session's figures",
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
    assert path_hits("--data /work/data/test", "reports/x.md")
    assert path_hits("default=/tmp/x.onnx", "benchmarks/x.py")
    assert not path_hits("RUN python3 -m venv /opt/venv", "docker/Dockerfile")
    assert not path_hits("--data data/test --out runs/ft3", "reports/x.md")
