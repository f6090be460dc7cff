"""The test ledger (``reports/test-ledger.jsonl``): every freeze and every test-set score.

One JSON object per line, appended, never rewritten:

- ``{"event": "freeze", "set", "set_sha256", "generator", "date", "command"}`` when
  ``celldepth-train testset freeze|make`` freezes a folder;
- ``{"event": "score", "model", "model_sha256", "set", "set_sha256", "date", "command",
  "rescore_reason"}`` per model and frozen set when ``celldepth-train evaluate`` has written
  its report.

Two rules keep release numbers honest: a set name is bound to one content hash for good (a
changed set needs a new name), and a model (by sha256) is scored on a test set (by name or by
content) once; ``--rescore-reason "…"`` allows a second score and is recorded with it.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from celldepth.training.eval.manifest import TestSetError, TestSetId

DEFAULT_LEDGER = Path("reports/test-ledger.jsonl")


def now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


class Ledger:
    """The ledger file at ``path`` (absent: empty)."""

    def __init__(self, path: str | Path = DEFAULT_LEDGER) -> None:
        self.path = Path(path)

    def entries(self) -> list[dict[str, Any]]:
        """Every entry, oldest first; TestSetError naming the line if one is not JSON."""
        if not self.path.exists():
            return []
        out = []
        for i, line in enumerate(self.path.read_text(encoding="utf-8").splitlines(), start=1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise TestSetError(f"{self.path}: line {i}: not JSON ({exc})") from None
        return out

    def append(self, entries: Iterable[dict[str, Any]]) -> None:
        lines = "".join(json.dumps(e, sort_keys=True) + "\n" for e in entries)
        if not lines:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(lines)

    def check_name(self, name: str, sha256: str) -> None:
        """TestSetError if ``name`` is bound to other content by an earlier entry."""
        for e in self.entries():
            if e.get("set") == name and e.get("set_sha256") != sha256:
                raise TestSetError(
                    f"test set name {name!r} is bound to content sha256 "
                    f"{str(e.get('set_sha256'))[:12]}… ({self.path}, {e.get('event')} of "
                    f"{e.get('date')}); this content ({sha256[:12]}…) needs a new name"
                )

    def earlier_scores(self, model_sha256: str, ts: TestSetId) -> list[dict[str, Any]]:
        """Score entries of this model on this set (same name or same content)."""
        return [
            e
            for e in self.entries()
            if e.get("event") == "score"
            and e.get("model_sha256") == model_sha256
            and (e.get("set") == ts.name or e.get("set_sha256") == ts.sha256)
        ]

    def freeze_entry(self, ts: TestSetId, command: str) -> dict[str, Any]:
        return {
            "event": "freeze",
            "set": ts.name,
            "set_sha256": ts.sha256,
            "generator": ts.generator,
            "date": now(),
            "command": command,
        }


def check_release(
    ledger: Ledger, pairs: list[tuple[str, str, TestSetId]], reason: str | None
) -> None:
    """Before scoring: every frozen set's name still bound to its content, and no
    (model, set) pair of ``pairs`` (label, model sha256, set) scored before unless ``reason``.
    Raises TestSetError naming the first offending pair."""
    for label, sha, ts in pairs:
        if not ts.frozen:
            continue
        ledger.check_name(ts.name, ts.sha256)
        earlier = ledger.earlier_scores(sha, ts)
        if earlier and not (reason and reason.strip()):
            raise TestSetError(
                f"{label} (sha256 {sha[:12]}…) was already scored on test set {ts.name!r} "
                f"({earlier[0].get('date')}, {ledger.path}); a test set scores a model once: "
                'pass --rescore-reason "WHY" to score it again (recorded in the ledger)'
            )


def score_entries(
    pairs: list[tuple[str, str, TestSetId]], command: str, reason: str | None, report: str
) -> list[dict[str, Any]]:
    """The ledger lines of a finished evaluation: one per (model, frozen set)."""
    date = now()
    return [
        {
            "event": "score",
            "model": label,
            "model_sha256": sha,
            "set": ts.name,
            "set_sha256": ts.sha256,
            "date": date,
            "command": command,
            "rescore_reason": reason,
            "report": report,
        }
        for label, sha, ts in pairs
        if ts.frozen
    ]
