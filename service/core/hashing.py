"""Content hashes of files: the sha256 a model card, a provenance record or a test-set
manifest names a file by (hex, lowercase; the file is streamed in 1 MiB chunks)."""

from __future__ import annotations

import hashlib
from pathlib import Path

CHUNK = 1 << 20


def sha256_file(path: Path) -> str:
    """The sha256 hex digest of the bytes of ``path``."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()
