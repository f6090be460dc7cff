"""Dataset format: round trip, real-rig folders without depth/, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from celldepth.core.dataset import (
    Dataset,
    DatasetMeta,
    parse_contacts_csv,
    write_meta,
    write_sample,
)
from celldepth.core.errors import DatasetError


def _sample(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    image = rng.integers(0, 255, size=(24, 32), dtype=np.uint8)
    points = np.array([[1.0, 2.0, 0.03], [10.5, 7.0, 3.25], [31.0, 23.0, -0.04]])
    depth = rng.random((24, 32)).astype(np.float32) * 5
    return image, points, ["substrate", "cell", "substrate"], depth


def test_round_trip(tmp_path: Path) -> None:
    image, points, kinds, depth = _sample(np.random.default_rng(0))
    meta = DatasetMeta(pixel_size_um=0.1465, modality="phase", source="synthetic", extra={"a": 1})
    write_meta(tmp_path, meta)
    write_sample(tmp_path, "s0", image, points, kinds, depth)
    write_sample(tmp_path, "s1", image, points, kinds)
    ds = Dataset(tmp_path)
    assert ds.names == ["s0", "s1"]
    assert ds.meta.pixel_size_um == 0.1465 and ds.meta.modality == "phase"
    assert ds.meta.extra == {"a": 1}
    np.testing.assert_array_equal(ds.image("s0"), image)
    c = ds.contacts("s0")
    np.testing.assert_allclose(c.points, points, atol=1e-4)
    assert c.kinds == kinds
    assert ds.has_depth("s0") and not ds.has_depth("s1")
    d = ds.depth("s0")
    assert d is not None and d.dtype == np.float32
    np.testing.assert_array_equal(d, depth)
    assert ds.depth("s1") is None
    assert not list(tmp_path.rglob("*.tmp")), "temporary files left behind"


def test_real_rig_folder(tmp_path: Path) -> None:
    """No dataset.json, no depth/, images as tif / jpg / 16-bit png / RGB."""
    (tmp_path / "images").mkdir()
    (tmp_path / "contacts").mkdir()
    rgb = np.zeros((8, 10, 3), np.uint8)
    rgb[..., 0] = 200  # red in RGB order
    tifffile.imwrite(tmp_path / "images" / "a.tif", np.full((8, 10), 1000, np.uint16))
    cv2.imwrite(str(tmp_path / "images" / "b.jpg"), np.full((8, 10), 90, np.uint8))
    cv2.imwrite(str(tmp_path / "images" / "c.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    (tmp_path / "images" / "notes.txt").write_text("ignored")
    for n in "abc":
        (tmp_path / "contacts" / f"{n}.csv").write_text("x,y,height_um\n1,2,0.5\n3,4,1.5\n")
    ds = Dataset(tmp_path)
    assert ds.names == ["a", "b", "c"]
    assert ds.meta.pixel_size_um == pytest.approx(0.293)
    assert ds.image("a").dtype == np.uint16
    assert ds.image("b").shape == (8, 10)
    assert ds.image("c")[0, 0, 0] == 200
    assert ds.contacts("a").kinds == ["unknown", "unknown"]
    assert not ds.has_depth("a") and ds.depth("a") is None


def test_missing_contacts_error_names_file(tmp_path: Path) -> None:
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "x.png"), np.zeros((4, 4), np.uint8))
    ds = Dataset(tmp_path)
    with pytest.raises(DatasetError, match=r"contacts/x\.csv"):
        ds.contacts("x")
    with pytest.raises(KeyError, match="nope"):
        ds.image("nope")


def test_missing_images_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="images/"):
        Dataset(tmp_path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("a,b,c\n1,2,3\n", "header"),
        ("x,y,height_um\n1,2\n", "row 0: expected 3 fields"),
        ("x,y,height_um\n1,2,3\n1,zz,3\n", "row 1: not a number"),
        ("x,y,height_um,kind\n1,2,3,nucleus\n", "row 0: kind"),
        ("x,y,height_um\n1,2,nan\n", "row 0: non-finite"),
    ],
)
def test_csv_errors(text: str, match: str) -> None:
    with pytest.raises(DatasetError, match=match):
        parse_contacts_csv(text, where="f.csv")


def test_bad_meta(tmp_path: Path) -> None:
    (tmp_path / "images").mkdir()
    (tmp_path / "dataset.json").write_text(json.dumps({"pixel_size_um": -1}))
    with pytest.raises(DatasetError, match="pixel_size_um"):
        Dataset(tmp_path)
    (tmp_path / "dataset.json").write_text("{not json")
    with pytest.raises(DatasetError, match="invalid JSON"):
        Dataset(tmp_path)


def test_float_and_rgba_images_and_exact_contacts_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    frame = (rng.random((24, 32)) * 3).astype(np.float32)
    rgba = rng.integers(0, 65535, size=(24, 32, 4), dtype=np.uint16)
    points = np.column_stack([rng.uniform(0, 31, 9), rng.uniform(0, 23, 9), rng.uniform(0, 5, 9)])
    assert write_sample(tmp_path, "f", frame, points, ["cell"] * 9).name == "f.tif"
    assert write_sample(tmp_path, "c", rgba, points, ["cell"] * 9).name == "c.png"
    ds = Dataset(tmp_path)
    for name, want in (("f", frame), ("c", rgba)):
        got = ds.image(name)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(ds.contacts(name).points, points)  # not rounded


def test_a_multi_page_tiff_reads_as_the_engine_decodes_it(tmp_path: Path) -> None:
    (tmp_path / "images").mkdir()
    page = np.arange(24 * 32, dtype=np.uint16).reshape(24, 32)
    with tifffile.TiffWriter(tmp_path / "images" / "m.tif") as tif:
        for k in range(3):
            tif.write(page + k, photometric="minisblack")
    np.testing.assert_array_equal(Dataset(tmp_path).image("m"), page)  # the first page
    (tmp_path / "images" / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(DatasetError, match=r"bad\.png: cannot decode image"):
        Dataset(tmp_path).image("bad")
