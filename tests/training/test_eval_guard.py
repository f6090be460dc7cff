"""How test sets are protected: a set known by its scenes (not its metadata files), test
scenes recognised by content wherever data enters, one ledger per repository keyed on the
weights and the set resolved by content (historical hashes included), the held-out rule in
every training entry point (celldepth.training.eval.guard, celldepth.training.eval.registry,
celldepth.training.eval.ledger)."""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path

import onnx
import pytest

from celldepth.core.dataset import Dataset
from celldepth.training import cli
from celldepth.training.adapt import data as rig
from celldepth.training.data.run_data import open_run_data
from celldepth.training.eval import evaluate_cli, guard, ledger, manifest, testset_cli
from celldepth.training.eval import registry as scene_registry
from celldepth.training.eval.manifest import TestSetError
from celldepth.training.export.retag import retag
from celldepth.training.tuning import tta_sweep
from tests.training.test_evaluate import _tiny_onnx

TINY = ["--width", "160", "--height", "128", "--count", "2", "--contacts", "60", "--workers", "1"]


def _simulate(out: Path, seed: int, *flags: str) -> Path:
    assert cli.main(["simulate", "--out", str(out), "--seed", str(seed), *TINY, *flags]) == 0
    return out


@pytest.fixture(scope="module")
def frozen(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(a tiny simulated set frozen as tiny-sim2, a registry holding only it)."""
    root = tmp_path_factory.mktemp("sets")
    data = _simulate(root / "tiny-sim2", 902)
    manifest.freeze(data, "tiny-sim2", "test")
    registry = root / "frozen_scenes.json"
    scene_registry.register([data], registry)
    return data, registry


@pytest.fixture()
def registry(frozen: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch) -> Path:
    """The test registry as every guard's default."""
    monkeypatch.setattr(scene_registry, "REGISTRY", frozen[1])
    return frozen[1]


@pytest.fixture()
def book(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The repository's ledger, for this test: ``$CELLDEPTH_LEDGER``."""
    path = tmp_path / "repo-ledger.jsonl"
    monkeypatch.setenv(ledger.LEDGER_ENV, str(path))
    return path


def _copy(frozen: Path, out: Path) -> Path:
    """A byte-for-byte copy of the frozen set without its testset.json."""
    shutil.copytree(frozen, out, ignore=shutil.ignore_patterns(manifest.MANIFEST))
    return out


def _rewrite_metadata(folder: Path) -> None:
    """dataset.json and split.json as other code writes them (module names, split method, a
    simulate_config block), the scenes untouched."""
    meta = json.loads((folder / "dataset.json").read_text())
    meta["planner"] = {"module": "service.core.planner", "strategy": "regions"}
    meta["simulate_config"] = {"seed": 902, "written_by": "another version"}
    (folder / "dataset.json").write_text(json.dumps(meta, indent=4))
    split = (
        json.loads((folder / "split.json").read_text()) if (folder / "split.json").exists() else {}
    )
    split["method"] = "service.training.split.by_name"
    (folder / "split.json").write_text(json.dumps(split))


def _evaluate(model: Path, data: Path, out: Path, *extra: str) -> int:
    parser = argparse.ArgumentParser()
    evaluate_cli.add_arguments(parser)
    argv = ["--model", str(model), "--data", str(data), "--counts", "20", "--out", str(out)]
    argv += ["--methods", "delaunay", "--threads", "1", "--bootstrap", "20", "--no-uncertainty"]
    return evaluate_cli.run(parser.parse_args([*argv, "--quiet", *extra]))


def _with_weights(path: Path, weights: str) -> Path:
    model = onnx.load(str(path))
    model.metadata_props.add(key="weights_sha256", value=json.dumps(weights))
    onnx.save(model, str(path))
    return path


def test_the_committed_registry_holds_every_frozen_standard_set() -> None:
    """Every standard set the repository's ledger records a freeze of is registered, with all
    its scenes (a set frozen later must be registered: `celldepth-train testset register`),
    and every hash the ledger and the bundled model's card name a set by resolves to it."""
    from celldepth.training.eval import testsets

    reg = scene_registry.load_registry()  # also checks each sha256 against its scenes
    assert reg.path == scene_registry.REGISTRY and reg.path.name == "frozen_scenes.json"
    book = ledger.Ledger(ledger.REPO_ROOT / ledger.LEDGER_FILE)
    frozen = {e["set"] for e in book.entries() if e.get("event") == "freeze"}
    specs = [s for s in testsets.standard() if s.name() in frozen]
    assert len(specs) >= 8
    for spec in specs:
        scenes = reg.sets[spec.name()]["scenes"]
        assert len(scenes) == spec.count, spec.name()
        for files in scenes.values():
            assert all(len(files[k] or "") == 64 for k in manifest.SCENE_FILES), spec.name()
    assert len(reg.by_image) == sum(len(e["scenes"]) for e in reg.sets.values())  # none shared
    lines = [e for e in book.entries() if e.get("set") in reg.sets]
    assert lines and all(reg.resolve(e["set_sha256"]) == e["set"] for e in lines)
    card = json.loads((ledger.REPO_ROOT / "service/models/celldepth-default.json").read_text())
    named = {d["testset"]["name"]: d["testset"]["sha256"] for d in card["test_data"].values()}
    assert len(named) >= 8 and all(reg.resolve(sha) == name for name, sha in named.items())


def test_a_set_is_its_scenes_not_its_metadata_files(
    frozen: tuple[Path, Path], tmp_path: Path
) -> None:
    """The scene hash covers each scene's image, contacts and depth files and the pixel size;
    dataset.json's other fields, split.json and scenes.jsonl leave it unchanged."""
    copy = _copy(frozen[0], tmp_path / "copy")
    sha, n_scenes = manifest.scene_sha256(frozen[0])
    assert n_scenes == 2 and manifest.scene_sha256(copy) == (sha, 2)
    _rewrite_metadata(copy)
    (copy / "scenes.jsonl").unlink()
    assert manifest.content_sha256(copy) != manifest.content_sha256(frozen[0])
    assert manifest.scene_sha256(copy)[0] == sha
    scenes, px = manifest.scene_hashes(copy)
    assert manifest.identity_sha256(scenes, px) == sha
    assert manifest.identity_sha256(scenes, px * 2) != sha  # the pixel size is scored
    depth = copy / "depth" / "scene_0001.tif"
    data = bytearray(depth.read_bytes())
    data[-1] ^= 1  # one bit of the dense truth
    depth.write_bytes(bytes(data))
    assert manifest.scene_sha256(copy)[0] != sha


def test_a_copy_of_a_frozen_set_is_refused_by_train_tuning_and_adapt(
    frozen: tuple[Path, Path], registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = _copy(frozen[0], tmp_path / "captures" / "dev")
    before = manifest.content_sha256(copy)
    argv = ["train", "--data", str(copy), "--out", str(tmp_path / "run"), "--steps", "1"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(r"train: training data: .* scene.* of the frozen test set .*", err), err
    assert not (tmp_path / "run" / "last.pt").exists()
    assert (
        cli.main(["adapt", "--data", str(tmp_path / "captures"), "--out", str(tmp_path / "a")]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(r"adapt: adapt --data: .*scene_0000 has the image and contacts.*", err), err
    with pytest.raises(TestSetError, match=r"tta_sweep: .* 2 scene.* 'tiny-sim2'"):
        tta_sweep.sweep({}, copy, None, [20], 1, ["none"])
    with pytest.raises(
        TestSetError, match=r"adapt --data: .*scene_0000 has the image and contacts"
    ):
        rig.select_folders(rig.dataset_folders([tmp_path / "captures"]), None)
    assert manifest.content_sha256(copy) == before  # refused before any split.json was written
    with pytest.raises(TestSetError, match="cannot be frozen again as 'renamed'"):
        testset_cli.freeze_folder(copy, "renamed", ledger.Ledger(tmp_path / "l.jsonl"), "x")


def test_one_test_scene_under_another_name_in_a_dev_set_is_refused(
    frozen: tuple[Path, Path], registry: Path, tmp_path: Path
) -> None:
    dev = _simulate(tmp_path / "dev", 31)
    open_run_data([dev], 0.5)  # development data pass
    image = Dataset(frozen[0]).image_path("scene_0001")
    shutil.copy(image, dev / "images" / "extra.png")  # the image alone: other contacts
    shutil.copy(dev / "contacts" / "scene_0000.csv", dev / "contacts" / "extra.csv")
    with pytest.raises(TestSetError, match="extra has the image of tiny-sim2/scene_0001"):
        open_run_data([dev], 0.5)


def test_evaluate_scores_a_copy_under_the_frozen_name_and_records_it(
    frozen: tuple[Path, Path], registry: Path, book: Path, tmp_path: Path
) -> None:
    copy = _copy(frozen[0], tmp_path / "copy")
    model = _tiny_onnx(tmp_path / "m.onnx", 0)
    assert _evaluate(model, copy, tmp_path / "r1", "--allow-unfrozen") == 0
    report = json.loads((tmp_path / "r1" / "evaluation.json").read_text())
    ts = report["datasets"]["main"]["testset"]
    assert ts["name"] == "tiny-sim2" and ts["frozen"] is True
    assert [(e["set"], e["model"]) for e in map(json.loads, book.read_text().splitlines())] == [
        ("tiny-sim2", "m.onnx")
    ]
    assert _evaluate(model, frozen[0], tmp_path / "r2") == 2  # the original: scored already
    part = _copy(frozen[0], tmp_path / "part")
    for sub in ("images/scene_0000.png", "contacts/scene_0000.csv", "depth/scene_0000.tif"):
        (part / sub).unlink()
    with pytest.raises(TestSetError, match=r"not that set's scenes \(scene_0000 missing\)"):
        guard.identify_set(part, allow_unfrozen=True)
    assert _evaluate(model, part, tmp_path / "r3", "--allow-unfrozen") == 2


def test_a_retag_is_the_same_model_to_the_ledger(
    frozen: tuple[Path, Path], registry: Path, book: Path, tmp_path: Path
) -> None:
    model = _with_weights(_tiny_onnx(tmp_path / "m.onnx", 0), "ab" * 32)
    assert _evaluate(model, frozen[0], tmp_path / "r1") == 0
    again = tmp_path / "m-retagged.onnx"
    again.write_bytes(retag(model.read_bytes(), {"version": "2"}).SerializeToString())
    assert again.read_bytes() != model.read_bytes()
    assert _evaluate(again, frozen[0], tmp_path / "r2") == 2
    assert not (tmp_path / "r2" / "evaluation.json").exists()
    other = _with_weights(_tiny_onnx(tmp_path / "n.onnx", 1), "cd" * 32)
    assert _evaluate(other, frozen[0], tmp_path / "r3") == 0  # other weights: a new model
    entries = [json.loads(line) for line in book.read_text().splitlines()]
    assert [e["model_key"] for e in entries] == ["ab" * 32, "cd" * 32]
    assert all("ledger" not in e for e in entries)  # the repository's: no private mark


def test_old_ledger_lines_match_by_file_and_by_retag_source(tmp_path: Path) -> None:
    old = {"event": "score", "model_sha256": "f" * 64, "set": "s", "set_sha256": "1" * 64}
    ts = manifest.TestSetId("s", "1" * 64, True)
    book = ledger.Ledger(tmp_path / "old.jsonl")
    book.append([old])
    assert book.earlier_scores(ledger.ModelKey("w" * 64, "f" * 64), ts)
    assert book.earlier_scores(ledger.ModelKey("w" * 64, "e" * 64, "f" * 64), ts)
    assert not book.earlier_scores(ledger.ModelKey("w" * 64, "e" * 64), ts)


def test_one_ledger_from_any_working_directory(
    frozen: tuple[Path, Path], registry: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(ledger.LEDGER_ENV, raising=False)
    monkeypatch.setattr(ledger, "REPO_ROOT", tmp_path / "repo")
    model = _tiny_onnx(tmp_path / "m.onnx", 0)
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    monkeypatch.chdir(tmp_path / "a")
    assert ledger.Ledger().path == ledger.Ledger(ledger.DEFAULT_LEDGER).path
    assert ledger.Ledger().path == tmp_path / "repo" / "reports" / "test-ledger.jsonl"
    assert _evaluate(model, frozen[0], tmp_path / "r1") == 0
    monkeypatch.chdir(tmp_path / "b")
    assert _evaluate(model, frozen[0], tmp_path / "r2") == 2  # the same ledger, read from b
    assert len((tmp_path / "repo" / "reports" / "test-ledger.jsonl").read_text().splitlines()) == 1
    private = ["--ledger", str(tmp_path / "private.jsonl")]
    assert _evaluate(model, frozen[0], tmp_path / "r3", *private) == 2  # a registered set
    assert not (tmp_path / "private.jsonl").exists()


def test_a_private_ledger_marks_its_lines(tmp_path: Path) -> None:
    book = ledger.Ledger(tmp_path / "private.jsonl")
    assert book.private
    book.append([{"event": "freeze", "set": "x"}])
    assert json.loads(book.path.read_text())["ledger"] == "private"


def test_held_out_family_and_contrast_are_refused_in_training_data(
    registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from celldepth.training.eval import testsets

    family, contrast, _ = testsets.heldout_choice()
    held = _simulate(tmp_path / "held", 41, "--family", family, "--contrast", contrast)
    other = _simulate(tmp_path / "other-contrast", 42, "--family", family, "--contrast", "phase")
    open_run_data([other], 0.5)  # the family alone, in another contrast, is allowed
    assert cli.main(["train", "--data", str(other), str(held), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert (
        err.startswith("train: ") and f"held-out family '{family}' in contrast '{contrast}'" in err
    )
    with pytest.raises(TestSetError, match=r"adapt --data: .* held-out family"):
        rig.select_folders([held], None)
    (held / "scenes.jsonl").unlink()  # still simulated from the pair: dataset.json says so
    with pytest.raises(TestSetError, match=r"no scenes\.jsonl"):
        guard.refuse_heldout_scenes(held, "train")
    meta = json.loads((held / "dataset.json").read_text())
    del meta["generator_settings"]
    (held / "dataset.json").write_text(json.dumps(meta))
    guard.refuse_heldout_scenes(held, "adapt --data")  # captured-like data carry no family


def test_register_refuses_other_scenes_under_a_registered_name(
    frozen: tuple[Path, Path], tmp_path: Path
) -> None:
    reg = tmp_path / "registry.json"
    scene_registry.register([frozen[0]], reg)
    again = scene_registry.register([frozen[0]], reg)["sets"]
    assert again == scene_registry.load_registry(reg).sets
    other = _simulate(tmp_path / "other", 77)
    manifest.freeze(other, "tiny-sim2", "test")
    with pytest.raises(TestSetError, match="registered with other scenes"):
        scene_registry.register([other], reg)
    with pytest.raises(TestSetError, match="missing"):
        scene_registry.load_registry(tmp_path / "absent.json")
    text = json.loads(reg.read_text())
    text["sets"]["tiny-sim2"]["scenes"]["scene_0000"]["depth"] = "0" * 64
    reg.write_text(json.dumps(text))
    with pytest.raises(TestSetError, match="not their scenes' scene hash"):
        scene_registry.load_registry(reg)


def test_other_metadata_files_are_the_same_set_and_one_changed_scene_is_not(
    frozen: tuple[Path, Path], registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A regenerated set whose dataset.json / split.json newer code wrote is the registered set
    under its name (without testset.json; with a stale one after `verify --repair`; frozen
    again under its name); a folder with one scene changed is refused under that name."""
    want = scene_registry.load_registry(registry).sets["tiny-sim2"]["sha256"]
    regen = tmp_path / "regen"
    shutil.copytree(frozen[0], regen)  # the frozen set's testset.json comes along
    _rewrite_metadata(regen)
    no_manifest = _copy(regen, tmp_path / "regen-bare")
    ts = guard.identify_set(no_manifest)
    assert (ts.name, ts.sha256, ts.frozen) == ("tiny-sim2", want, True)
    assert cli.main(["testset", "verify", str(no_manifest)]) == 0
    assert "tiny-sim2 sha256 " + want + " ok; no testset.json" in capsys.readouterr().out
    with pytest.raises(TestSetError, match="no longer matches its manifest"):
        guard.identify_set(regen)  # a stale manifest: its files changed
    assert cli.main(["testset", "verify", str(regen)]) == 1
    assert "--repair" in capsys.readouterr().err
    assert cli.main(["testset", "verify", "--repair", str(regen)]) == 0
    assert "testset.json rewritten" in capsys.readouterr().out
    assert (manifest.read_manifest(regen) or {})["sha256"] == want
    assert guard.identify_set(regen).name == "tiny-sim2"
    book = ledger.Ledger(tmp_path / "l.jsonl")
    frozen_again = testset_cli.freeze_folder(no_manifest, "tiny-sim2", book, "freeze")
    assert frozen_again["sha256"] == want and frozen_again["name"] == "tiny-sim2"

    changed = _copy(frozen[0], tmp_path / "changed")
    csv = changed / "contacts" / "scene_0001.csv"
    csv.write_text(csv.read_text() + csv.read_text().splitlines()[-1] + "\n")  # one more contact
    assert manifest.scene_sha256(changed)[0] != want
    with pytest.raises(TestSetError, match=r"not that set's scenes \(scene_0001 changed\)"):
        guard.identify_set(changed, allow_unfrozen=True)
    with pytest.raises(TestSetError, match=r"'tiny-sim2' is a registered test set .*scene_0001"):
        testset_cli.freeze_folder(changed, "tiny-sim2", book, "freeze")
    assert manifest.read_manifest(changed) is None
    with pytest.raises(TestSetError, match="not a registered test set's"):
        guard.repair(changed, "repair")
    shutil.copy(frozen[0] / manifest.MANIFEST, changed / manifest.MANIFEST)
    assert cli.main(["testset", "verify", "--repair", str(changed)]) == 1
    assert "scene_0001 changed" in capsys.readouterr().err


def test_an_old_ledger_line_on_the_historical_hash_still_blocks_a_rescore(
    frozen: tuple[Path, Path], book: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Lines written when the set was named by its folder hash (the registry's
    historical_sha256) bind the name and count as scores of the same set, under its name or
    another."""
    old_sha, _ = manifest.content_sha256(frozen[0])  # what freeze and score lines recorded
    reg = tmp_path / "registry.json"
    scene_registry.register([frozen[0]], reg, {"tiny-sim2": [old_sha]})
    monkeypatch.setattr(scene_registry, "REGISTRY", reg)
    assert scene_registry.load_registry().resolve(old_sha) == "tiny-sim2"
    model = _with_weights(_tiny_onnx(tmp_path / "m.onnx", 0), "ab" * 32)
    line = {"event": "score", "model_key": "ab" * 32, "set": "tiny-sim2", "set_sha256": old_sha}
    book.write_text(
        json.dumps({"event": "freeze", "set": "tiny-sim2", "set_sha256": old_sha}) + "\n"
    )
    with book.open("a") as fh:
        fh.write(json.dumps(line) + "\n")
    assert _evaluate(model, frozen[0], tmp_path / "r1") == 2  # scored once already
    assert not (tmp_path / "r1" / "evaluation.json").exists()
    why = ["--rescore-reason", "test of the historical hash"]
    assert _evaluate(model, frozen[0], tmp_path / "r2", *why) == 0  # the name is not rebound
    report = json.loads((tmp_path / "r2" / "evaluation.json").read_text())
    ts = report["datasets"]["main"]["testset"]
    assert ts["historical_sha256"] == [old_sha] and ts["sha256"] != old_sha
    assert json.loads(book.read_text().splitlines()[-1])["set_sha256"] == ts["sha256"]
    book.write_text(json.dumps(line | {"set": "sim2-main-before-rename"}) + "\n")
    assert _evaluate(model, frozen[0], tmp_path / "r3") == 2  # by content, under another name
    other = _with_weights(_tiny_onnx(tmp_path / "n.onnx", 1), "cd" * 32)
    assert _evaluate(other, frozen[0], tmp_path / "r4") == 0  # other weights: a new model
