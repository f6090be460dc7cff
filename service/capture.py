"""Capture for retraining (``--capture-dir DIR``, off by default).

Each successful /v1/complete becomes one sample of the dataset format (DESIGN.md), written by
celldepth.core.dataset.write_sample: ``contacts/NAME.csv`` then ``images/NAME.png`` (``.tif``
for a float image). The image stored is the frame the engine decoded and ran on (a TIFF's
first page, bool as uint8 0/255, other floats as float32), so training reads back exactly what
was served. Every file is written to a hidden temporary name, fsynced and renamed; the image
is renamed into place LAST, and ``celldepth.core.dataset.Dataset`` lists samples by their
image, so a sample is visible exactly when it is complete, and a crash (even kill -9) never
exposes half a sample. Leftover temporary files and contacts without an image are removed
when capture starts. A failing write (full disk, permissions) is logged and counted, and never
fails the request.

Requests whose pixel size differs from DIR's ``dataset.json`` go to the sub-dataset
``DIR/px{SIZE}um/`` so one dataset never mixes scales.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from celldepth.core import dataset
from celldepth.metrics import Metrics

log = logging.getLogger("celldepth.capture")
MAX_PENDING = 32
MAX_PENDING_BYTES = 512 * 1024 * 1024  # decoded frames waiting to be written, at most


class Capture:
    """Background writer of samples into a dataset folder."""

    def __init__(self, root: Path, metrics: Metrics, tip_diameter_um: float = 0.5) -> None:
        self.root = Path(root)
        self.metrics = metrics
        self.tip_diameter_um = tip_diameter_um
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="capture")
        self._pending = 0
        self._pending_bytes = 0
        self._lock = threading.Lock()
        self._count = 0
        self.root.mkdir(parents=True, exist_ok=True)
        self.recover(self.root)

    @staticmethod
    def recover(root: Path) -> int:
        """Delete temp files and contacts without an image under root (and sub-datasets)."""
        removed = 0
        for tmp in root.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)
            removed += 1
        for contacts in root.rglob("contacts"):
            images = contacts.parent / "images"
            stems = {p.stem for p in images.iterdir()} if images.is_dir() else set()
            for csv in contacts.glob("*.csv"):
                if csv.stem not in stems:
                    csv.unlink(missing_ok=True)
                    removed += 1
        return removed

    def submit(
        self,
        image: np.ndarray,
        points: np.ndarray,
        kinds: list[str],
        pixel_size_um: float,
        rid: str,
    ) -> None:
        """Queue one sample: the decoded frame (H, W[, C]) the engine used, its validated contacts
        (N, 3) and kinds. Dropped (logged, counted) when MAX_PENDING writes or MAX_PENDING_BYTES
        of frames are already waiting. ``image`` must not be modified afterwards."""
        with self._lock:
            full = self._pending > 0 and self._pending_bytes + image.nbytes > MAX_PENDING_BYTES
            if self._pending >= MAX_PENDING or full:
                self.metrics.captures.labels("dropped").inc()
                log.warning("capture queue full; sample %s dropped", rid)
                return
            self._pending += 1
            self._pending_bytes += image.nbytes
        self._pool.submit(self._write_logged, image, points.copy(), list(kinds), pixel_size_um, rid)

    def _write_logged(
        self, image: np.ndarray, points: np.ndarray, kinds: list[str], px: float, rid: str
    ) -> None:
        try:
            name = self.write(image, points, kinds, px, rid)
            self.metrics.captures.labels("ok").inc()
            log.debug("captured %s", name)
        except Exception as exc:  # full disk, permissions, undecodable image: never the request's
            self.metrics.captures.labels("failed").inc()
            log.error("capture of %s failed: %s", rid, exc)
        finally:
            with self._lock:
                self._pending -= 1
                self._pending_bytes -= image.nbytes

    def write(
        self, image: np.ndarray, points: np.ndarray, kinds: list[str], px: float, rid: str
    ) -> str:
        """Write one sample synchronously (celldepth.core.dataset.write_sample); returns its
        NAME."""
        folder = self._dataset_for(px)
        with self._lock:
            self._count += 1
            n = self._count
        safe = re.sub(r"[^A-Za-z0-9_-]", "", rid)[:24] or "req"
        name = f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{safe}-{n:06d}"
        dataset.write_sample(folder, name, image, points, kinds)
        return name

    def _dataset_for(self, px: float) -> Path:
        meta_path = self.root / "dataset.json"
        if not meta_path.exists():
            self._write_meta(self.root, px)
            return self.root
        root_px = dataset.DatasetMeta.from_json(json.loads(meta_path.read_text())).pixel_size_um
        if abs(root_px - px) <= 1e-9 * max(1.0, px):
            return self.root
        sub = self.root / f"px{px:g}um"
        sub.mkdir(exist_ok=True)
        if not (sub / "dataset.json").exists():
            self._write_meta(sub, px)
        return sub

    def _write_meta(self, folder: Path, px: float) -> None:
        source = "celldepth serve --capture-dir"
        dataset.write_meta(folder, dataset.DatasetMeta(px, self.tip_diameter_um, source=source))

    def close(self, wait: bool = True) -> None:
        self._pool.shutdown(wait=wait)
