"""The test ledger: every freeze and every test-set score, one file per repository.

Where: :func:`repository_ledger`, ``reports/test-ledger.jsonl`` at the root of the checkout
this package runs from (``$CELLDEPTH_LEDGER`` instead when set; a relative value is taken from
that root), so every working directory writes to the same file. ``--ledger PATH`` elsewhere
(tests, a rig's own test sets) is a private ledger: its lines carry ``"ledger": "private"``,
and a registered standard test set (celldepth.training.eval.registry) is never scored into one.

One JSON object per line, appended, never rewritten:

- ``{"event": "freeze", "set", "set_sha256", "generator", "date", "command"}`` when
  ``celldepth-train testset freeze|make`` freezes a folder;
- ``{"event": "score", "model", "model_sha256", "model_key", "set", "set_sha256", "date",
  "command", "rescore_reason", "report"}`` per model and frozen set when ``celldepth-train
  evaluate`` has written its report.

A model is known by its :class:`ModelKey`: ``model_key`` is the sha256 of its weights
(``weights_sha256`` of the ONNX metadata, the weights-only ``NAME.pt``), else the file's
sha256 (``model_sha256``), so a retag (same weights, new metadata) is the same model. Lines
written before ``model_key`` existed match by ``model_sha256``, also against the file a retag
came from (``retagged_from.sha256``).

A set is known by its scenes: ``set_sha256`` is its scene hash
(celldepth.training.eval.manifest.scene_sha256). Lines written before record the folder hash
instead; a standard set's are listed as its ``historical_sha256`` in the registry
(celldepth.training.eval.registry), and a folder whose older manifest binds one keeps it
(:attr:`TestSetId.historical`), so every line resolves to its set by content
(:attr:`TestSetId.hashes`).

Two rules keep release numbers honest: a set name is bound to one set of scenes for good (a
changed set needs a new name), and a model is scored on a test set (its name, or any line
whose hash is one of the set's) once; ``--rescore-reason "…"`` allows a second score and is
recorded with it.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from celldepth.training.eval import registry as frozen
from celldepth.training.eval.manifest import TestSetError, TestSetId

if TYPE_CHECKING:
    from celldepth.runtime.predictor import Predictor

REPO_ROOT = Path(__file__).resolve().parents[2]  # training/eval/ledger.py -> the checkout
LEDGER_ENV = "CELLDEPTH_LEDGER"
LEDGER_FILE = Path("reports/test-ledger.jsonl")


def repository_ledger() -> Path:
    """The repository's ledger, an absolute path (module docstring)."""
    path = Path(os.environ.get(LEDGER_ENV) or LEDGER_FILE)
    return path if path.is_absolute() else REPO_ROOT / path


DEFAULT_LEDGER = repository_ledger()  # the command lines' default: Ledger() looks it up again


def now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


@dataclass(frozen=True)
class ModelKey:
    """What the ledger knows a model by: ``key`` (its weights' sha256, else the file's), the
    ONNX file's sha256 and the sha256 of the file it was retagged from (or None)."""

    key: str
    file: str
    retagged_from: str | None = None

    @classmethod
    def of(cls, model: Predictor) -> ModelKey:
        meta = model.metadata()
        weights = meta.get("weights_sha256")
        source = meta.get("retagged_from")
        origin = source.get("sha256") if isinstance(source, dict) else None
        file = model.card.sha256
        return cls(str(weights) if weights else file, file, str(origin) if origin else None)

    def matches(self, entry: dict[str, Any]) -> bool:
        """True when a ledger line names this model (by key, by file or by retag source)."""
        mine = {self.key, self.file, self.retagged_from} - {None}
        return bool(mine & ({entry.get("model_key"), entry.get("model_sha256")} - {None}))


class Ledger:
    """The ledger file at ``path`` (absent: empty); None or :data:`DEFAULT_LEDGER`: the
    repository's (:func:`repository_ledger`, looked up now). ``private`` when it is another."""

    def __init__(self, path: str | Path | None = None) -> None:
        if path is None or Path(path) == DEFAULT_LEDGER:
            self.path = repository_ledger()
        else:
            self.path = Path(path).absolute()
        self.private = self.path.resolve() != repository_ledger().resolve()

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
        """Append ``entries`` (a private ledger's marked ``"ledger": "private"``)."""
        mark = {"ledger": "private"} if self.private else {}
        lines = "".join(json.dumps({**e, **mark}, sort_keys=True) + "\n" for e in entries)
        if not lines:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(lines)

    def check_name(self, ts: TestSetId) -> None:
        """TestSetError if ``ts.name`` is bound to other content by an earlier entry (a hash
        that is none of ``ts.hashes``)."""
        for e in self.entries():
            if e.get("set") == ts.name and e.get("set_sha256") not in ts.hashes:
                raise TestSetError(
                    f"test set name {ts.name!r} is bound to content sha256 "
                    f"{str(e.get('set_sha256'))[:12]}… ({self.path}, {e.get('event')} of "
                    f"{e.get('date')}); this content ({ts.sha256[:12]}…) needs a new name"
                )

    def earlier_scores(self, model: ModelKey, ts: TestSetId) -> list[dict[str, Any]]:
        """Score entries of this model (:meth:`ModelKey.matches`) on this set: its name, or a
        hash of ``ts.hashes`` (the same scenes under any name, old lines by their historical
        hash)."""
        return [
            e
            for e in self.entries()
            if e.get("event") == "score"
            and model.matches(e)
            and (e.get("set") == ts.name or e.get("set_sha256") in ts.hashes)
        ]

    def has_freeze(self, ts: TestSetId) -> bool:
        """True when a freeze line already binds ``ts``'s name to its content (any of
        ``ts.hashes``)."""
        return any(
            e.get("event") == "freeze"
            and e.get("set") == ts.name
            and e.get("set_sha256") in ts.hashes
            for e in self.entries()
        )

    def freeze_entry(self, ts: TestSetId, command: str) -> dict[str, Any]:
        return {
            "event": "freeze",
            "set": ts.name,
            "set_sha256": ts.sha256,
            "generator": ts.generator,
            "date": now(),
            "command": command,
        }


Pair = tuple[str, ModelKey, TestSetId]  # (model file name, its key, a scored set)


def check_release(
    ledger: Ledger, pairs: list[Pair], reason: str | None, registry: Path | None = None
) -> None:
    """Before scoring: every frozen set's name still bound to its content, no registered set
    (``registry``, default celldepth.training.eval.registry.REGISTRY) scored into a private
    ledger, and no (model, set) pair of ``pairs`` scored before unless ``reason``. Raises
    TestSetError naming the first offending pair."""
    registered = frozen.load_registry(registry).sets
    for label, key, ts in pairs:
        if not ts.frozen:
            continue
        if ledger.private and ts.name in registered:
            raise TestSetError(
                f"test set {ts.name!r} is a registered standard set: its scores go to the "
                f"repository's ledger ({repository_ledger()}), not to {ledger.path}"
            )
        ledger.check_name(ts)
        earlier = ledger.earlier_scores(key, ts)
        if earlier and not (reason and reason.strip()):
            raise TestSetError(
                f"{label} (model key {key.key[:12]}…) was already scored on test set {ts.name!r} "
                f"({earlier[0].get('date')}, {ledger.path}); a test set scores a model once: "
                'pass --rescore-reason "WHY" to score it again (recorded in the ledger)'
            )


def score_entries(
    pairs: list[Pair], command: str, reason: str | None, report: str
) -> list[dict[str, Any]]:
    """The ledger lines of a finished evaluation: one per (model, frozen set)."""
    date = now()
    return [
        {
            "event": "score",
            "model": label,
            "model_sha256": key.file,
            "model_key": key.key,
            "set": ts.name,
            "set_sha256": ts.sha256,
            "date": date,
            "command": command,
            "rescore_reason": reason,
            "report": report,
        }
        for label, key, ts in pairs
        if ts.frozen
    ]
