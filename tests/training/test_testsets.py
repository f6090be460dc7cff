"""Frozen, named test sets: the manifest's content hash, freezing, the ledger's name binding,
the standard list and `celldepth-train testset`."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from celldepth.training import cli
from celldepth.training.eval import manifest, testset_cli, testsets
from celldepth.training.eval.ledger import Ledger
from celldepth.training.eval.manifest import TestSetError
from tests.training.tiny_scenes import write_dataset


def test_content_hash_is_what_coreutils_print(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "d", count=2, seed=1, shape=(32, 32), contacts=20)
    (data / "images" / ".s000.png.x.tmp").write_bytes(b"half-written")  # hidden: not content
    sha, n_files = manifest.content_sha256(data)
    assert n_files == 7  # dataset.json + 2 × (image, contacts, depth)
    script = (
        "find . -type f ! -name testset.json ! -path '*/.*' -printf '%P\\n' "
        "| LC_ALL=C sort | xargs sha256sum | sha256sum"
    )
    if shutil.which("sha256sum") is None:
        pytest.skip("no coreutils sha256sum")
    out = subprocess.run(["bash", "-c", script], cwd=data, capture_output=True, text=True)
    assert out.stdout.split()[0] == sha
    manifest.freeze(data, "tiny", "test")
    assert manifest.content_sha256(data)[0] == sha  # the manifest is not part of the content


def test_freeze_binds_the_content_and_verify_catches_any_change(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "d", count=2, seed=1, shape=(32, 32), contacts=20)
    first = manifest.freeze(data, "tiny-sim9", "celldepth-train testset freeze d --name tiny-sim9")
    assert first["files"] == 7 and first["scenes"] == 2 and len(first["sha256"]) == 64
    assert set(first) >= {"name", "sha256", "generator", "command", "created", "frozen_by"}
    assert manifest.freeze(data, "tiny-sim9", "again") == first  # same name and content: no-op
    with pytest.raises(TestSetError, match="already frozen as 'tiny-sim9'"):
        manifest.freeze(data, "other-name", "x")
    assert manifest.verify(data).sha256 == first["sha256"]
    csv = data / "contacts" / "s001.csv"
    csv.write_text(csv.read_text().replace(",cell", ",substrate", 1))
    with pytest.raises(TestSetError, match="no longer matches its manifest"):
        manifest.verify(data)
    with pytest.raises(TestSetError, match="already frozen"):
        manifest.freeze(data, "tiny-sim9", "re-freeze after a change")
    with pytest.raises(TestSetError, match="name"):
        manifest.check_name("../escape")


def test_a_name_is_bound_to_one_content_in_the_ledger(tmp_path: Path) -> None:
    book = Ledger(tmp_path / "ledger.jsonl")
    a = write_dataset(tmp_path / "a", count=1, seed=1, shape=(32, 32), contacts=20)
    b = write_dataset(tmp_path / "b", count=1, seed=2, shape=(32, 32), contacts=20)
    testset_cli.freeze_folder(a, "main-sim9", book, "freeze a")
    with pytest.raises(TestSetError, match="bound to content"):
        testset_cli.freeze_folder(b, "main-sim9", book, "freeze b")  # new content, old name
    assert manifest.read_manifest(b) is None
    testset_cli.freeze_folder(b, "main-sim10", book, "freeze b")
    assert [(e["event"], e["set"]) for e in book.entries()] == [
        ("freeze", "main-sim9"),
        ("freeze", "main-sim10"),
    ]


def test_standard_list_names_carry_the_generator_and_the_held_out_choice(tmp_path: Path) -> None:
    assert testsets.generator_tag("celldepth-sim 2") == "sim2"
    specs = testsets.standard(tmp_path / "missing.yaml")
    names = [s.name("celldepth-sim 7") for s in specs]
    assert names[0] == "bf-main-sim7" and all(n.endswith("-sim7") for n in names)
    assert {"phase", "dense", "sparse", "40x", "hoffman", "dic"} <= {s.base for s in specs}
    assert specs[-1].base == "heldout-neuron-dic"
    assert len({s.seed for s in specs}) == len(specs)  # no two sets share scenes
    recipe = tmp_path / "recipe.yaml"
    recipe.write_text("stages: []\nheld_out:\n  family: epithelial\n  contrast: hoffman\n")
    assert testsets.heldout_choice(recipe)[:2] == ("epithelial", "hoffman")
    recipe.write_text("data:\n  heldout_family: rounded\n  heldout_contrast: phase\n")
    held = testsets.standard(recipe)[-1]
    assert held.base == "heldout-rounded-phase"
    args = held.simulate_args("out")
    assert args[:6] == ["--out", "out", "--count", "30", "--seed", "9"]
    assert args[args.index("--family") + 1] == "rounded" and "--contacts" in args


def test_testset_make_simulates_freezes_and_never_remakes(tmp_path: Path) -> None:
    spec = testsets.TestSetSpec(
        "tiny", "test", 1, 5, ("--width", "96", "--height", "80", "--contacts", "30")
    )
    book = Ledger(tmp_path / "ledger.jsonl")
    assert testset_cli.make_sets([spec], tmp_path / "root", book, 1, dry=False) == 0
    out = tmp_path / "root" / spec.name()
    ts = manifest.verify(out)
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["command"].startswith(f"celldepth-train simulate --out {out} --count 1 --seed 5")
    assert json.loads((out / "testset.json").read_text())["generator"] == meta["generator"]
    assert [e["set_sha256"] for e in book.entries()] == [ts.sha256]
    assert testset_cli.make_sets([spec], tmp_path / "root", book, 1, dry=False) == 0  # verified
    assert len(book.entries()) == 1


def test_testset_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["testset", "make", "--all", "--root", str(tmp_path), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(testsets.standard())
    assert all(line.startswith("celldepth-train simulate --out") for line in lines)
    assert not any(tmp_path.iterdir())  # a dry run writes nothing
    data = write_dataset(tmp_path / "d", count=1, seed=1, shape=(32, 32), contacts=20)
    ledger = ["--ledger", str(tmp_path / "l.jsonl")]
    assert cli.main(["testset", "freeze", str(data), "--name", "tiny-sim9", *ledger]) == 0
    assert cli.main(["testset", "verify", str(data)]) == 0
    assert "tiny-sim9 sha256" in capsys.readouterr().out
    (data / "dataset.json").write_text("{}")
    assert cli.main(["testset", "verify", str(data)]) == 1
    assert cli.main(["testset", "freeze", str(data), "--name", "tiny-sim10", *ledger]) == 2
    assert "already frozen as 'tiny-sim9'" in capsys.readouterr().err
    assert cli.main(["testset", "list"]) == 0
    assert "heldout-" in capsys.readouterr().out


def test_the_held_out_set_is_held_out_of_the_training_recipe() -> None:
    import yaml

    from celldepth.training.sim.families import FAMILIES
    from celldepth.training.sim.optics import CONTRASTS

    fam, con, source = testsets.heldout_choice()
    assert source == "recipe.yaml", "training/configs/recipe.yaml names no held-out pair"
    assert testsets.standard()[-1].base == f"heldout-{fam}-{con}"
    recipe = yaml.safe_load(testsets.RECIPE.read_text())
    for part in recipe["parts"]:
        flags = part.get("flags", {})
        families = flags.get("family", ["hela"])
        contrasts = flags.get("contrast", ["brightfield"])
        families = list(FAMILIES) if "mixed" in families else families
        contrasts = list(CONTRASTS) if "mixed" in contrasts else contrasts
        assert fam not in families and con not in contrasts, part["name"]
