"""celldepth.core.symmetry: the dihedral transforms invert, and the ensemble averages them."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.core import symmetry


@pytest.mark.parametrize("mode", list(symmetry.MODES))
def test_every_transform_inverts_on_a_non_square_array(mode: str) -> None:
    arr = np.random.default_rng(0).random((1, 1, 5, 7)).astype(np.float32)
    for sym in symmetry.MODES[mode]:
        moved = sym.forward(arr)
        assert moved.shape[-2:] == ((7, 5) if sym.transpose else (5, 7))
        np.testing.assert_array_equal(sym.inverse(moved), arr)


def test_modes_are_distinct_group_elements() -> None:
    arr = np.arange(12, dtype=np.float32).reshape(3, 4)
    square = np.arange(16, dtype=np.float32).reshape(4, 4)
    for mode, syms in symmetry.MODES.items():
        assert len(syms) == {"none": 1, "hflip": 2, "flip4": 4, "d4": 8}[mode]
        images = {sym.forward(square).tobytes() for sym in syms}
        assert len(images) == len(syms), mode
    assert symmetry.MODES["hflip"][1].forward(arr)[0, 0] == arr[0, -1]


def test_ensemble_of_a_position_dependent_run() -> None:
    """run returns each pixel's column index: the mirrored passes average it to a constant."""
    inputs = {"image": np.zeros((1, 1, 4, 6), np.float32)}

    def columns(feed: dict[str, np.ndarray]) -> np.ndarray:
        h, w = feed["image"].shape[-2:]
        return np.broadcast_to(np.arange(w, dtype=np.float32), (1, 1, h, w))

    one = symmetry.ensemble(columns, inputs, "none")
    np.testing.assert_array_equal(one[0, 0, 0], np.arange(6))
    two = symmetry.ensemble(columns, inputs, "hflip")
    np.testing.assert_allclose(two, 2.5)
    assert two.dtype == np.float32 and two.shape == (1, 1, 4, 6)
    eight = symmetry.ensemble(columns, inputs, "d4")  # transposed passes see 4 columns
    np.testing.assert_allclose(eight, (2.5 + 1.5) / 2)


def test_ensemble_of_an_equivariant_run_is_that_run() -> None:
    rng = np.random.default_rng(1)
    inputs = {"fill": rng.random((1, 1, 8, 8)).astype(np.float32)}
    out = symmetry.ensemble(lambda f: f["fill"] * 2.0, inputs, "d4")
    np.testing.assert_allclose(out, inputs["fill"] * 2.0, rtol=1e-6)


@pytest.mark.parametrize("bad", ["rot45", "", None, 4])
def test_unknown_mode_names_where(bad: object) -> None:
    with pytest.raises(ValueError, match="model metadata 'tta': must be one of"):
        symmetry.from_metadata({"tta": bad})


def test_mode_is_case_insensitive_and_defaults_to_none() -> None:
    assert symmetry.from_metadata({}) == "none"
    assert symmetry.check_mode(" Flip4 ") == "flip4"
