"""Every command block of README.md runs against the live server and writes valid files.

The fenced ```bash and ```python blocks are executed in order of appearance, each in a fresh
shell in its own temporary folder that links the repository's ``examples/`` and the running
interpreter's virtual environment as ``.venv``. The shell has the documented environment only:
the system's ``PATH`` without any virtual environment on it (a block that wants ``.venv/bin``
says so), ``HOME``, ``LANG``, and the variables below. A block preceded by
``<!-- readme-test: skip (reason) -->`` is not run (the reason is required). The README's
addresses ``127.0.0.1:8080`` and ``127.0.0.1:50051`` are replaced by the test server's
(``CELLDEPTH_URL``, the CLI's default server, is set to it); when the server wants a token,
``curl`` (a shell function) and ``.venv/bin/grpcurl`` (a wrapper script) send it, and
``CELLDEPTH_API_TOKEN`` holds it for the CLI and
the SDK. Every file a block writes is checked by its suffix: height maps must be float32
480×640 and close to the example's true height. Files go to ``out/`` (git ignores it), so a
user's commands leave the checkout clean; a file a block writes elsewhere fails the test. The
quick start prints the MAE that the README's text says to expect.

Also here: the README stays short and its links resolve, ``examples/make_examples.py``
reproduces the committed examples, docs/configuration.md names every setting, and the
simulator runs without the train extra, as the README says.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import cv2
import numpy as np
import pytest
import tifffile

from tests.contract.conftest import Server

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
EXAMPLES = ROOT / "examples"
SHAPE = (480, 640)
MAX_README_LINES = 250
SKIP = re.compile(r"<!--\s*readme-test:\s*skip\s*\((?P<reason>[^)]*)\)\s*-->")
FENCE = re.compile(r"^```(?P<lang>\w*)\s*$")
BLOCK_TIMEOUT_S = 300
# A map from the examples must be this close to the scene's true height (µm): the network's
# MAE is ~0.26 µm on the bright-field example, Delaunay's ~0.3-0.4; a blank or shifted map is
# off by ~1 µm.
MAX_MAE_UM = 0.6


@dataclass(frozen=True)
class Block:
    """One fenced block of the README: language, code, first line number, skip reason."""

    lang: str
    code: str
    line: int
    skip: str | None


def readme_blocks(text: str) -> list[Block]:
    """The ```bash / ```python blocks of ``text``, each with the skip marker before it, if any."""
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m or not m.group("lang"):
            i += 1
            continue
        end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
        before = next((lines[j] for j in range(i - 1, -1, -1) if lines[j].strip()), "")
        marker = SKIP.search(before)
        if m.group("lang") in ("bash", "python"):
            code = "\n".join(lines[i + 1 : end]) + "\n"
            blocks.append(Block(m.group("lang"), code, i + 1, marker and marker.group("reason")))
        i = end + 1
    return blocks


BLOCKS = readme_blocks(README.read_text(encoding="utf-8"))
RUNNABLE = [b for b in BLOCKS if b.skip is None]


GRPCURL_WITH_TOKEN = """#!/bin/sh
# grpcurl, plus the test server's token when it wants one (the README says to add -H).
if [ -n "${CELLDEPTH_API_TOKEN:-}" ]; then
  exec %s -H "authorization: Bearer $CELLDEPTH_API_TOKEN" "$@"
fi
exec %s "$@"
"""


def _workdir(tmp: Path) -> Path:
    """A folder where the README's relative paths resolve: examples/ and .venv linked in.

    ``.venv`` mirrors the running environment entry by entry; its ``bin/grpcurl`` adds the
    test server's token, as the README tells a user of a server with a token to do.
    """
    (tmp / "examples").symlink_to(EXAMPLES, target_is_directory=True)
    venv, real = tmp / ".venv", Path(sys.prefix)
    (venv / "bin").mkdir(parents=True)
    for entry in real.iterdir():
        if entry.name != "bin":
            (venv / entry.name).symlink_to(entry)
    for entry in (real / "bin").iterdir():
        if entry.name != "grpcurl":
            (venv / "bin" / entry.name).symlink_to(entry)
        else:
            wrapper = venv / "bin" / "grpcurl"
            wrapper.write_text(GRPCURL_WITH_TOKEN % (entry, entry))
            wrapper.chmod(0o755)
    return tmp


def _localize(code: str, server: Server) -> str:
    http = urlsplit(server.base_url).netloc
    return code.replace("127.0.0.1:8080", http).replace("127.0.0.1:50051", server.grpc_target)


def _environment(server: Server) -> dict[str, str]:
    keep = ("HOME", "LANG", "LC_ALL", "TMPDIR", "SSL_CERT_FILE")
    env = {k: os.environ[k] for k in keep if k in os.environ}
    env["PATH"] = system_path(os.environ.get("PATH", os.defpath))
    env["CELLDEPTH_URL"] = server.base_url  # the CLI's default server (127.0.0.1:8080 in README)
    if server.token:
        env["CELLDEPTH_API_TOKEN"] = server.token
    return env


def system_path(path: str) -> str:
    """``path`` without the folders of any Python virtual environment (one with pyvenv.cfg)."""
    parts = [p for p in path.split(os.pathsep) if p]
    return os.pathsep.join(p for p in parts if not (Path(p).parent / "pyvenv.cfg").is_file())


BASH_PRELUDE = """set -eo pipefail
if [ -n "${CELLDEPTH_API_TOKEN:-}" ]; then
  curl() { command curl -H "Authorization: Bearer $CELLDEPTH_API_TOKEN" "$@"; }
fi
"""


def run_block(block: Block, server: Server, cwd: Path) -> subprocess.CompletedProcess[str]:
    code = _localize(block.code, server)
    if block.lang == "bash":
        cmd = ["bash", "-c", BASH_PRELUDE + code]
    else:
        cmd = [sys.executable, "-c", code]
    return subprocess.run(
        cmd,
        cwd=cwd,
        env=_environment(server),
        capture_output=True,
        text=True,
        timeout=BLOCK_TIMEOUT_S,
    )


def _truths() -> list[np.ndarray]:
    return [tifffile.imread(p) for p in sorted(EXAMPLES.glob("*-height.tif"))]


def check_height_map(depth: np.ndarray, where: str) -> None:
    """float32 (480, 640), finite, within the contact range, close to one example's truth."""
    assert depth.dtype == np.float32 and depth.shape == SHAPE, (where, depth.dtype, depth.shape)
    assert np.isfinite(depth).all() and depth.min() >= -1.0 and depth.max() <= 50.0, where
    mae = min(float(np.abs(depth - t).mean()) for t in _truths())
    assert mae < MAX_MAE_UM, f"{where}: MAE {mae:.3f} µm vs the closest example truth"


def _check_json(path: Path) -> None:
    doc: Any = json.loads(path.read_text())
    if isinstance(doc, dict):
        assert not str(doc.get("type", "")).startswith("urn:celldepth:problem"), doc
        for key in ("depth_b64", "depth"):  # REST answer / gRPC answer as grpcurl prints it
            if key in doc:
                raw = np.frombuffer(base64.b64decode(doc[key]), dtype="<f4")
                check_height_map(raw.reshape(doc["height"], doc["width"]), path.name)
        if "targets" in doc:
            assert doc["targets"] and {"x", "y", "region"} <= set(doc["targets"][0]), path.name


def check_output(path: Path, strict: bool) -> None:
    """A file a README block wrote: valid for its suffix (a height map, image, JSON, CSV).

    ``strict`` (files in the block's folder itself: answers of the server) also requires every
    height map to match one example's true height; files in subfolders (a simulated dataset)
    only need to be readable and of the frame's size.
    """
    suffix = path.suffix.lower()
    assert path.stat().st_size > 0, f"{path.name} is empty"
    if suffix in (".npy", ".tif", ".tiff"):
        depth = np.load(path) if suffix == ".npy" else tifffile.imread(path)
        if strict:
            check_height_map(depth, path.name)
        else:
            assert depth.shape == SHAPE, path
    elif suffix == ".png":
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert image is not None and image.shape[:2] == SHAPE, path
    elif suffix == ".json" and strict:
        _check_json(path)
    elif suffix == ".csv":
        rows = path.read_text().splitlines()
        assert rows[0].startswith("x,y,") and len(rows) > 1, path


def _written(cwd: Path) -> list[Path]:
    """Files the block wrote (the linked examples/ and .venv are not entered)."""
    return sorted(
        Path(top) / name
        for top, dirs, files in os.walk(cwd)
        for name in files
        if Path(top) != cwd / ".venv" and not Path(top).is_relative_to(cwd / ".venv")
    )


# Where a README block may write, relative to the checkout: folders that .gitignore ignores.
OUTPUT_DIRS = ("out", "data", "runs")


def test_output_folders_are_ignored_by_git() -> None:
    ignored = (ROOT / ".gitignore").read_text().splitlines()
    for name in OUTPUT_DIRS:
        assert f"/{name}/" in ignored or f"{name}/" in ignored, f".gitignore lacks /{name}/"


# A path a README command writes (-o, --out, --ledger, >): under OUTPUT_DIRS, or a user's own
# folder that the README names in capitals (DIR, TESTDIR).
WRITES = re.compile(r"(?:\s-o|--out|--ledger|\s>)\s+([\w./$-]+)")


def test_every_readme_command_writes_outside_the_tracked_files() -> None:
    """Skipped blocks too: a user's commands leave the checkout clean (no answer in its root,
    no line in the project's own test ledger)."""
    for block in BLOCKS:
        for target in WRITES.findall(block.code):
            top = target.split("/", 1)[0]
            ok = top in OUTPUT_DIRS or top.isupper() or target.startswith("$")
            assert ok, f"README line {block.line} writes {target} into the checkout"
        if "testset freeze" in block.code or "celldepth-train evaluate" in block.code:
            assert "--ledger runs/" in block.code, f"README line {block.line}: the default ledger"


def test_the_admin_call_says_the_server_needs_a_token() -> None:
    """/v1/admin/ answers 403 on a server without CELLDEPTH_API_TOKEN: the README says to set
    it before `make serve` wherever it shows the call."""
    text = README.read_text(encoding="utf-8")
    for block in BLOCKS:
        if "/v1/admin/" in block.code:
            before = "\n".join(text.splitlines()[max(0, block.line - 8) : block.line])
            assert "CELLDEPTH_API_TOKEN=" in before and "make serve" in before, before


def test_system_path_drops_virtual_environments(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "pyvenv.cfg").write_text("home = /usr/bin\n")
    path = os.pathsep.join([str(venv / "bin"), "/usr/bin", "/bin"])
    assert system_path(path) == os.pathsep.join(["/usr/bin", "/bin"])


def expected_quick_start_mae(text: str) -> float:
    """The MAE (µm) that the README's quick start says its last line prints."""
    m = re.search(r"`MAE vs truth (\d+\.\d+) µm`", text)
    assert m is not None, "the quick start says which MAE to expect"
    return float(m.group(1))


def test_readme_is_short_and_its_links_resolve() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= MAX_README_LINES
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if not target.startswith(("http://", "https://")):
            assert (ROOT / target).exists(), f"README links to a missing {target}"


def test_readme_blocks_are_marked() -> None:
    """Skips say why, stay few, and the quick start runs."""
    assert all(b.skip.strip() for b in BLOCKS if b.skip is not None)
    assert len(BLOCKS) - len(RUNNABLE) <= 4
    assert any("/v1/complete" in b.code and "out/depth.npy" in b.code for b in RUNNABLE)
    assert any(".venv/bin/grpcurl -plaintext" in b.code for b in RUNNABLE)


@pytest.mark.parametrize("block", RUNNABLE, ids=[f"line{b.line}" for b in RUNNABLE])
def test_readme_block_runs(block: Block, server: Server, tmp_path: Path) -> None:
    if (
        "grpcurl" in block.code
        and shutil.which("grpcurl", path=str(Path(sys.prefix) / "bin")) is None
    ):
        pytest.fail("grpcurl is not in .venv/bin (the tools extra: install/venv.sh)")
    cwd = _workdir(tmp_path)
    done = run_block(block, server, cwd)
    assert done.returncode == 0, (
        f"README line {block.line} exited {done.returncode}\n"
        f"stdout:\n{done.stdout[-3000:]}\nstderr:\n{done.stderr[-3000:]}"
    )
    for file in _written(cwd):
        where = file.relative_to(cwd).parts[0]
        assert where in OUTPUT_DIRS, f"README line {block.line} wrote {file.name} outside out/"
        check_output(file, strict=file.parent == cwd / "out")
    promised = re.findall(r"(?:-o|--out|>)\s+([\w./-]+\.(?:npy|tif|png|json|csv))", block.code)
    for name in promised:
        assert (cwd / name).is_file(), f"README line {block.line} promised {name}"
    if "out/depth.npy" in block.code:  # the quick start: the map, a colour preview, the summary
        preview = cv2.imread(str(cwd / "out" / "depth.png"), cv2.IMREAD_COLOR)
        assert preview is not None and preview.shape == (*SHAPE, 3)
        m = re.search(r"MAE vs truth (\d+\.\d+) µm", done.stdout)
        assert m is not None, done.stdout
        expected = expected_quick_start_mae(README.read_text(encoding="utf-8"))
        assert abs(float(m.group(1)) - expected) <= 0.005, (m.group(0), expected)


def test_examples_are_reproducible(tmp_path: Path) -> None:
    """examples/make_examples.py gives the committed images, contacts and true heights."""
    cmd = [sys.executable, str(EXAMPLES / "make_examples.py"), "--out", str(tmp_path)]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, timeout=BLOCK_TIMEOUT_S)
    manifest = json.loads((EXAMPLES / "manifest.json").read_text())
    assert manifest == json.loads((tmp_path / "manifest.json").read_text())
    for name in ("brightfield", "phase"):
        for suffix in ("-contacts.csv", "-contacts.json"):
            assert (tmp_path / f"{name}{suffix}").read_text() == (
                EXAMPLES / f"{name}{suffix}"
            ).read_text()
        for suffix, read in ((".png", _png), ("-height.tif", tifffile.imread)):
            np.testing.assert_array_equal(
                read(tmp_path / f"{name}{suffix}"), read(EXAMPLES / f"{name}{suffix}")
            )
    made = json.loads((tmp_path / "brightfield-grpc.json").read_text())
    kept = json.loads((EXAMPLES / "brightfield-grpc.json").read_text())
    assert made["contacts"] == kept["contacts"] and made["pixel_size_um"] == 0.293
    image = _png(base64.b64decode(made["image"]))
    np.testing.assert_array_equal(image, _png(EXAMPLES / "brightfield.png"))
    assert (EXAMPLES / "brightfield-height.tif").stat().st_size < 1_000_000  # compressed


def _png(source: Path | bytes) -> np.ndarray:
    """The decoded pixels of a PNG file or of PNG bytes."""
    data = source if isinstance(source, bytes) else source.read_bytes()
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None
    return image


def test_configuration_doc_lists_every_setting() -> None:
    """docs/configuration.md names every CELLDEPTH_* setting of celldepth serve."""
    settings = pytest.importorskip("celldepth.settings")
    text = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    documented = set(re.findall(r"CELLDEPTH_[A-Z_]+", text))
    missing = [name for name, _, _ in settings.settings_table() if name not in documented]
    assert not missing, f"docs/configuration.md lacks {missing}"


def test_simulate_runs_without_the_train_extra(tmp_path: Path) -> None:
    """As the README says, `celldepth-train simulate` needs only what `make serve` installs."""
    blocked = ("tqdm", "torch", "matplotlib", "yaml", "onnx", "onnxscript")
    code = (
        "import sys\n"
        f"for name in {blocked!r}:\n"
        "    sys.modules[name] = None  # importing it raises ImportError\n"
        "from celldepth.training.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = ["simulate", "--out", str(tmp_path / "demo"), "--count", "1", "--seed", "7"]
    done = subprocess.run(
        [sys.executable, "-c", code, *args, "--workers", "1"],
        capture_output=True,
        text=True,
        timeout=BLOCK_TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    check_output(tmp_path / "demo" / "images" / "scene_0000.png", strict=False)
    check_output(tmp_path / "demo" / "depth" / "scene_0000.tif", strict=False)
