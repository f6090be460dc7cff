"""benchmarks/bench_layers.py with two timed runs per graph: the JSON has every section; the
GatherElements and DeformConv formulations of the NSPN steps agree; the non-negative NSPN
keeps a checkerboard within its initial range (maximum principle) while the signed affinities
leave it. No timing is compared with anything."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from benchmarks import bench_layers  # noqa: E402


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("layers") / "layers.json"
    threads = torch.get_num_threads()
    try:
        assert bench_layers.main(["--runs", "2", "--draws", "2", "--json", str(out)]) == 0
    finally:
        torch.set_num_threads(threads)  # the script pins torch to one thread
    return dict(json.loads(out.read_text()))


def test_json_has_every_section(result: dict) -> None:
    assert result["settings"]["ort_intra_op_threads"] == 1
    assert result["settings"]["torch_threads"] == 1
    assert result["command"].startswith("python benchmarks/bench_layers.py --runs 2 --draws 2")
    nspn = result["nspn"]
    for key in ("gather_elements_ms", "deform_conv_ms", "nspn_module_ms"):
        assert nspn[key]["n"] == 2 and nspn[key]["median"] > 0, key
    assert nspn["graph_ops"] == {"GatherElements": 6, "DeformConv": 6}
    levels = result["upsample"]["levels"]
    assert [lv["in_ch"] for lv in levels] == [48, 36, 24]
    for lv in levels:
        assert lv["mac_ratio"] == 4.0  # 4×4 taps against 2×2 per input pixel
        assert lv["k2"]["out_hw"] == lv["k4"]["out_hw"] == [2 * n for n in lv["in_hw"]]
        assert lv["k2"]["ms"]["median"] > 0 and lv["k4"]["ms"]["median"] > 0


def test_deform_conv_formulation_matches_the_project_steps(result: dict) -> None:
    assert result["nspn"]["max_abs_diff_um"] < 1e-4  # heights up to 6 µm, float32


def test_nonnegative_affinities_keep_the_initial_range(result: dict) -> None:
    growth = result["growth"]
    assert growth["initial_range"] == [-1.0, 1.0] and len(growth["draws"]) == 2
    assert growth["nonneg_within_initial_range"]
    for draw in growth["draws"]:
        assert -1.0 - 1e-5 <= draw["nonneg"]["min"] <= draw["nonneg"]["max"] <= 1.0 + 1e-5
        assert draw["signed"]["max_abs"] > 10.0  # the signed form amplifies the checkerboard
