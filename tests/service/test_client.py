"""Client SDK over both transports against a live in-process server; retries; CLI; imports."""

from __future__ import annotations

import argparse
import base64
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from celldepth.client import (
    DepthClient,
    InvalidInput,
    NotReady,
    Overloaded,
    RequestWarning,
    Unauthorized,
)
from celldepth.client.cli_complete import add_arguments as complete_args
from celldepth.client.cli_complete import run as complete_run
from celldepth.client.exceptions import TransportError
from celldepth.core import baselines
from tests.service.conftest import CONTACTS, Live, make_image, png

Factory = Callable[..., Live]


def clients(live: Live, **kw: object) -> list[DepthClient]:
    return [
        DepthClient(live.http_url, transport="rest", **kw),  # type: ignore[arg-type]
        DepthClient(live.grpc_target, transport="grpc", **kw),  # type: ignore[arg-type]
    ]


def test_both_transports_give_the_same_depth(live_factory: Factory) -> None:
    live = live_factory()
    image = make_image()
    arr = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    results = []
    for client in clients(live):
        with client:
            client.wait_until_ready(10)
            results.append(client.complete(image, arr, method="delaunay"))
            tuples = [(c["x"], c["y"], c["height_um"]) for c in CONTACTS]
            again = client.complete(png(image), tuples, pixel_size_um=0.293, method="delaunay")
            np.testing.assert_array_equal(again.depth, results[-1].depth)
            assert client.model()["methods"] == ["auto", *baselines.FILLS]
            targets = client.plan(make_image(96, 128), count=8, strategy="uniform")
            assert 0 < len(targets) <= 8
    rest, grpc_ = results
    assert rest.depth.dtype == np.float32 and rest.depth.shape == image.shape
    np.testing.assert_array_equal(rest.depth, grpc_.depth)
    assert rest.contacts_used == grpc_.contacts_used == 4 and rest.request_id


def test_typed_errors_carry_the_field_violations(live_factory: Factory) -> None:
    live = live_factory(api_token="tok")
    bad = [*CONTACTS[:3], {"x": 5, "y": 4, "height_um": 1e6}]
    for client in clients(live, token="tok", retries=0):
        with pytest.raises(InvalidInput) as info:
            client.complete(make_image(), [CONTACTS[0]], method="delaunay")
        assert info.value.errors[0].field == "contacts"
        with pytest.raises(InvalidInput) as info:
            client.complete(make_image(), bad, method="delaunay")
        assert (info.value.errors[0].field, info.value.errors[0].index) == ("contacts.height_um", 3)
        with pytest.raises(NotReady):
            client.complete(make_image(), CONTACTS, method="network")  # no model here
        client.close()
    for client in clients(live, token="wrong", retries=0):
        with client, pytest.raises(Unauthorized):
            client.model()


class FlakyTransport:
    def __init__(self, failures: list[Exception]) -> None:
        self.failures = failures
        self.calls = 0

    def model(self, full: bool = False) -> dict[str, str]:
        self.calls += 1
        if self.failures:
            raise self.failures.pop(0)
        return {"name": "ok"}


def test_retries_honour_retry_after_then_give_up() -> None:
    waits: list[float] = []
    client = DepthClient("http://127.0.0.1:9", retries=3, backoff_s=0.1, sleep=waits.append)
    flaky = FlakyTransport(
        [Overloaded("busy", 429, retry_after_s=2.0), NotReady("warming", 503, retry_after_s=0.1)]
    )
    client._transport = flaky
    assert client.model() == {"name": "ok"}
    assert waits == [2.0, 0.2] and flaky.calls == 3
    client._transport = FlakyTransport([NotReady("no network model", 503)])
    with pytest.raises(NotReady):
        client.model()  # 503 without Retry-After is permanent
    client._transport = FlakyTransport([TransportError("down")] * 5)
    waits.clear()
    with pytest.raises(TransportError):
        client.model()
    assert waits == [0.1, 0.2, 0.4]
    client._transport = FlakyTransport([InvalidInput("no", 422)])
    with pytest.raises(InvalidInput):
        client.model()  # never retried


def cli_args(live: Live, tmp_path: Path, out: Path, *extra: str) -> argparse.Namespace:
    """Parsed `celldepth complete` arguments for the test image and contacts, method delaunay."""
    image, contacts = tmp_path / "a.png", tmp_path / "c.json"
    image.write_bytes(png(make_image()))
    contacts.write_text(json.dumps(CONTACTS))
    parser = argparse.ArgumentParser()
    complete_args(parser)
    argv = [str(image), str(contacts), "--url", live.http_url, "-o", str(out)]
    return parser.parse_args([*argv, "--method", "delaunay", *extra])


def test_cli_complete_writes_a_calibrated_float32_tiff(
    live_factory: Factory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    live = live_factory()
    out = tmp_path / "depth.tif"
    args = cli_args(live, tmp_path, out, "--pixel-size-um", "0.1465")
    assert complete_run(args) == 0
    with tifffile.TiffFile(out) as tif:
        depth = tif.asarray()
        assert tif.imagej_metadata is not None and tif.imagej_metadata["unit"] == "um"
        pixels, per_um = tif.pages.first.tags["XResolution"].value
        assert per_um / pixels == pytest.approx(0.1465)
    assert depth.dtype == np.float32 and depth.shape == (48, 64)
    said = capsys.readouterr().err
    assert f"wrote {out}: TIFF float32 µm" in said and "0.1465 µm/px" in said
    args.method = "magic"
    args.force = True
    assert complete_run(args) == 1


@pytest.mark.parametrize(
    ("suffix", "said"),
    [
        (".npy", "float32 µm"),
        (".png", "uint16 nm"),
        (".json", "float32 little-endian µm"),
    ],
)
def test_cli_complete_says_format_unit_and_dtype(
    live_factory: Factory,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    suffix: str,
    said: str,
) -> None:
    live = live_factory()
    out = tmp_path / f"depth{suffix}"
    assert complete_run(cli_args(live, tmp_path, out, "--pixel-size-um", "0.293")) == 0
    assert said in capsys.readouterr().err
    if suffix == ".npy":
        depth = np.load(out)
        assert depth.dtype == np.float32
    elif suffix == ".png":
        nm = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
        assert nm is not None and nm.dtype == np.uint16
        depth = nm.astype(np.float32) / 1000
    else:
        body = json.loads(out.read_text())
        assert body["units"] == "um" and body["pixel_size_um"] == 0.293
        raw = np.frombuffer(base64.b64decode(body["depth_b64"]), "<f4")
        depth = raw.reshape(body["height"], body["width"])
    assert depth.shape == (48, 64)
    assert depth[4, 3] == pytest.approx(0.0, abs=1e-3) and depth[40, 30] == pytest.approx(4.0)


def test_cli_complete_keeps_an_existing_output_without_force(
    live_factory: Factory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    live = live_factory()
    out = tmp_path / "depth.npy"
    out.write_bytes(b"keep me")
    args = cli_args(live, tmp_path, out)
    assert complete_run(args) == 2
    assert out.read_bytes() == b"keep me"
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err
    args.force = True
    assert complete_run(args) == 0
    assert np.load(out).shape == (48, 64)
    err = capsys.readouterr().err
    assert "warning [pixel_size_default]" in err  # no --pixel-size-um: the server's default
    bad = cli_args(live, tmp_path, tmp_path / "depth.bmp")
    assert complete_run(bad) == 2 and not (tmp_path / "depth.bmp").exists()


def test_cli_plan_keeps_an_existing_output_without_force(
    live_factory: Factory, tmp_path: Path
) -> None:
    live = live_factory()
    image, out = tmp_path / "a.png", tmp_path / "targets.csv"
    image.write_bytes(png(make_image(96, 128)))
    out.write_text("keep me")
    cmd = [sys.executable, "-m", "celldepth.cli", "plan", str(image), "--count", "5"]
    cmd += ["--strategy", "uniform", "--url", live.http_url, "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--force" in done.stderr
    assert out.read_text() == "keep me"
    done = subprocess.run([*cmd, "--force"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert out.read_text().startswith("x,y,region\n")
    assert f"wrote {out}: CSV x,y,region" in done.stderr


def test_sdk_results_carry_warnings_and_the_pixel_size(live_factory: Factory) -> None:
    live = live_factory()
    um = [{**c, "x": c["x"] * 0.293, "y": c["y"] * 0.293} for c in CONTACTS]
    for client in clients(live):
        with client:
            good = client.complete(make_image(), CONTACTS, 0.1465, "delaunay", folds=0)
            assert good.warnings == [] and good.pixel_size_um == pytest.approx(0.1465)
            bad = client.complete(make_image(), um, method="delaunay", folds=0)
            assert [w.code for w in bad.warnings] == ["contacts_look_like_um", "pixel_size_default"]
            assert all(isinstance(w, RequestWarning) and w.message for w in bad.warnings)
            assert bad.pixel_size_um == pytest.approx(client.model()["pixel_size_um"])


def test_sdk_model_is_short_unless_full(live_factory: Factory) -> None:
    rest, grpc_ = clients(live_factory())
    with rest, grpc_:
        short = rest.model()
        assert "metadata" not in short and short["headline_metrics"] == []
        full = rest.model(full=True)
        assert {k: full[k] for k in short} == short and "metadata" in full
        assert set(short) - {"headline_metrics"} <= set(grpc_.model())  # GetModel: whole card


def test_cli_plan_prints_csv(live_factory: Factory, tmp_path: Path) -> None:
    live = live_factory()
    image = tmp_path / "a.png"
    image.write_bytes(png(make_image(96, 128)))
    cmd = [sys.executable, "-m", "celldepth.cli", "plan", str(image), "--count", "5"]
    cmd += ["--strategy", "uniform", "--url", live.http_url]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=True).stdout
    lines = out.strip().splitlines()
    assert lines[0] == "x,y,region" and 1 < len(lines) <= 6


def test_sdk_imports_without_onnxruntime_or_torch() -> None:
    code = (
        "import sys\n"
        "for name in ('onnxruntime', 'torch'):\n"
        "    sys.modules[name] = None  # any import of them would now fail\n"
        "import celldepth.client as c\n"
        "c.DepthClient('http://127.0.0.1:1')\n"
        "c.DepthClient('127.0.0.1:1', transport='grpc')\n"
        "import celldepth.client.cli_complete, celldepth.client.cli_plan\n"
        "server = ('celldepth.engine', 'celldepth.api.rest', 'fastapi')\n"
        "bad = [m for m in sys.modules if m.startswith(server)]\n"
        "assert not bad, bad\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "ok", done.stderr
