"""Capture for retraining: dataset format, the very frame the engine decoded, atomicity (a reader
never sees half a sample, also under kill -9), full disk, scale folders."""

from __future__ import annotations

import errno
import io
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np
import pytest
import tifffile

from celldepth.capture import Capture
from celldepth.core import imageio
from celldepth.engine import CompleteRequest, Engine
from celldepth.metrics import Metrics
from tests.service.conftest import CONTACTS, contacts_json, make_image, png

dataset = pytest.importorskip("celldepth.core.dataset")


def complete_samples(root: Path) -> list[str]:
    """Names of the samples the training loader sees; fails if any of them is incomplete."""
    data = dataset.Dataset(root)
    for name in data.names:
        assert data.image(name).size > 0
        assert len(data.contacts(name).points) >= 3
    return list(data.names)


def test_request_becomes_a_dataset_sample(
    engine_factory: Callable[..., Engine], tmp_path: Path
) -> None:
    engine = engine_factory(capture_dir=tmp_path / "cap")
    image = make_image()
    engine.complete(
        CompleteRequest(png(image), contacts_json(), method="delaunay", request_id="r1"),
        engine.model,
    )
    engine.capture.close()
    names = complete_samples(tmp_path / "cap")
    assert len(names) == 1 and "r1" in names[0]
    data = dataset.Dataset(tmp_path / "cap")
    np.testing.assert_array_equal(data.image(names[0]), image)
    pts = data.contacts(names[0]).points
    np.testing.assert_allclose(pts[:, 2], [c["height_um"] for c in CONTACTS])
    meta = json.loads((tmp_path / "cap" / "dataset.json").read_text())
    assert meta["pixel_size_um"] == pytest.approx(0.293)


def _tiff(*pages: np.ndarray) -> bytes:
    """A TIFF with one page per array (one series: a stack reader sees (pages, H, W))."""
    buf = io.BytesIO()
    tifffile.imwrite(buf, np.stack(pages) if len(pages) > 1 else pages[0], photometric="minisblack")
    return buf.getvalue()


def _tiffs() -> dict[str, bytes]:
    rng = np.random.default_rng(4)
    page = (rng.random((48, 64)) * 255).astype(np.uint8)
    return {
        "3 pages": _tiff(page, page // 2, page // 3),
        "4 pages": _tiff(*[page] * 4),
        "bool": _tiff(page > 128),
        "float64": _tiff(rng.random((48, 64)) * 3.0),
    }


@pytest.mark.parametrize("kind", list(_tiffs()))
def test_the_captured_sample_is_the_frame_the_engine_decoded(
    engine_factory: Callable[..., Engine], tmp_path: Path, kind: str
) -> None:
    data = _tiffs()[kind]
    served = imageio.decode_image(data)  # what the engine runs on: page 0, uint8 / float32
    engine = engine_factory(capture_dir=tmp_path / "cap")
    result = engine.complete(
        CompleteRequest(data, contacts_json(), method="delaunay"), engine.model
    )
    assert result.depth.shape == served.shape[:2]
    engine.capture.close()
    (name,) = complete_samples(tmp_path / "cap")
    stored = dataset.Dataset(tmp_path / "cap").image(name)
    assert (stored.shape, stored.dtype) == (served.shape, served.dtype)
    np.testing.assert_array_equal(stored, served)


def test_contacts_read_back_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(0, 63, 50), rng.uniform(0, 47, 50), rng.uniform(0, 9, 50)])
    name = Capture(tmp_path, Metrics()).write(make_image(), pts, ["cell"] * 50, 0.293, "x")
    np.testing.assert_array_equal(dataset.Dataset(tmp_path).contacts(name).points, pts)


def test_a_reader_never_sees_a_partial_sample(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before and after every rename of a write, the reader lists only complete samples."""
    real_replace = os.replace
    seen: list[list[str]] = []

    def listed() -> list[str]:
        return complete_samples(tmp_path) if (tmp_path / "images").is_dir() else []

    def replace(src: str | Path, dst: str | Path) -> None:
        assert Path(src).name.startswith(".") and str(src).endswith(".tmp")
        seen.append(listed())
        real_replace(src, dst)
        seen.append(listed())

    cap = Capture(tmp_path, Metrics())
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    monkeypatch.setattr(dataset.os, "replace", replace)
    first = cap.write(make_image(), pts, ["unknown"] * len(pts), 0.293, "a")
    second = cap.write(make_image(seed=1), pts, ["unknown"] * len(pts), 0.293, "b")
    # dataset.json, then per sample its contacts and (last) its image
    assert seen == [[], [], [], [], [], [first], [first], [first], [first], [first, second]]


def test_other_pixel_size_goes_to_its_own_dataset(tmp_path: Path) -> None:
    cap = Capture(tmp_path, Metrics())
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    kinds = ["unknown"] * len(pts)
    cap.write(make_image(), pts, kinds, 0.293, "a")
    cap.write(make_image(), pts, kinds, 0.1465, "b")
    assert len(complete_samples(tmp_path)) == 1
    assert len(complete_samples(tmp_path / "px0.1465um")) == 1
    meta = json.loads((tmp_path / "px0.1465um" / "dataset.json").read_text())
    assert meta["pixel_size_um"] == pytest.approx(0.1465)


def test_full_disk_is_logged_and_does_not_fail_the_request(
    engine_factory: Callable[..., Engine],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    def no_space(path: Path, data: bytes) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("celldepth.core.dataset.atomic_write", no_space)
    engine = engine_factory(capture_dir=tmp_path / "cap")
    result = engine.complete(
        CompleteRequest(png(make_image()), contacts_json(), method="delaunay"), engine.model
    )
    assert result.depth.shape == (48, 64)
    engine.capture.close()
    assert "No space left on device" in caplog.text
    assert engine.metrics.captures.labels("failed")._value.get() == 1


def test_recover_removes_temp_files_and_orphan_contacts(tmp_path: Path) -> None:
    for sub in ("images", "contacts"):
        (tmp_path / sub).mkdir()
    (tmp_path / "images" / ".x.png.1234.tmp").write_bytes(b"half")
    (tmp_path / "contacts" / "orphan.csv").write_text("x,y,height_um\n")
    (tmp_path / "contacts" / "kept.csv").write_text("x,y,height_um\n")
    (tmp_path / "images" / "kept.png").write_bytes(b"png")
    assert Capture.recover(tmp_path) == 2
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["kept.csv", "kept.png"]


def _start_server(capture: Path) -> tuple[subprocess.Popen[str], str]:
    cmd = [sys.executable, "-m", "celldepth.cli", "serve", "--http-port", "0", "--grpc-port", "-1"]
    cmd += ["--capture-dir", str(capture), "--threads", "1", "--workers", "2", "--queue-size", "64"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "CELLDEPTH_MODEL": "/nonexistent.onnx"}
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stderr is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        found = re.search(r'"http_port": (\d+)', line)
        if found:
            url = f"http://127.0.0.1:{found[1]}"
            while httpx.get(url + "/readyz").status_code != 200:
                time.sleep(0.05)
            threading.Thread(target=proc.stderr.read, daemon=True).start()  # keep the pipe drained
            return proc, url
    proc.kill()
    raise AssertionError("server did not start")


def test_kill_9_under_load_leaves_only_complete_samples(tmp_path: Path) -> None:
    capture = tmp_path / "cap"
    proc, url = _start_server(capture)
    image = png(make_image(384, 512))
    contacts = json.dumps([{**c, "x": c["x"] * 8, "y": c["y"] * 8} for c in CONTACTS])
    stop = threading.Event()

    def load() -> None:
        with httpx.Client(base_url=url, timeout=10) as client:
            while not stop.is_set():
                try:
                    client.post(
                        "/v1/complete",
                        files={"image": ("a.png", image), "contacts": ("c.json", contacts)},
                        data={"method": "nearest"},
                    )
                except httpx.HTTPError:
                    return

    threads = [threading.Thread(target=load) for _ in range(4)]
    for t in threads:
        t.start()
    try:
        deadline = time.monotonic() + 60
        while len(list((capture / "images").glob("*.png"))) < 5 and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        stop.set()
        for t in threads:
            t.join(15)
        proc.kill()
    names = complete_samples(capture)
    assert len(names) >= 5
    visible = {p.stem for p in (capture / "contacts").glob("*.csv")}
    assert set(names) <= visible  # every visible image has its contacts
    Capture.recover(capture)
    assert {p.stem for p in (capture / "contacts").glob("*.csv")} == set(names)
    assert not list(capture.rglob(".*.tmp"))
