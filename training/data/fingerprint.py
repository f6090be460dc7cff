"""Content hash of a dataset folder: what a run trained on, independent of where it lies.

``content_sha256(ROOT)`` = sha256 over, for every file the reader uses for training
(``images/*`` with an image extension and their ``contacts/*.csv``, not ``depth/``, not
``dataset.json``, whose ``command`` records paths), in sorted relative-path order::

    relative path (UTF-8, "/" separators) + b"\\0" + size (8 bytes, little-endian) + bytes

Files are streamed in 1 MiB chunks (a 240-scene 640×480 set hashes in well under a second).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from celldepth.core.dataset import IMAGE_EXTENSIONS

CHUNK = 1 << 20


def training_files(root: str | Path) -> list[Path]:
    """The files of ``root`` that training reads, sorted by relative path."""
    root = Path(root)
    files = [
        p
        for p in (root / "images").iterdir()
        if not p.name.startswith(".") and p.suffix.lower() in IMAGE_EXTENSIONS
    ]
    contacts = root / "contacts"
    if contacts.is_dir():
        stems = {p.stem for p in files}  # a CSV whose image is not yet in place is no sample
        files += [
            p
            for p in contacts.iterdir()
            if not p.name.startswith(".") and p.suffix == ".csv" and p.stem in stems
        ]
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def content_sha256(root: str | Path) -> tuple[str, int]:
    """(sha256 hex, number of files) of the training files of ``root`` (module docstring)."""
    root = Path(root)
    digest = hashlib.sha256()
    files = training_files(root)
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.stat().st_size.to_bytes(8, "little"))
        with open(path, "rb") as fh:
            while chunk := fh.read(CHUNK):
                digest.update(chunk)
    return digest.hexdigest(), len(files)


def dataset_record(root: str | Path) -> dict[str, Any]:
    """{"path", "content_sha256", "files"} of one dataset folder."""
    sha, count = content_sha256(root)
    return {"path": str(root), "content_sha256": sha, "files": count}
