"""The rig's adapt loop end to end: a new rig's captures, `celldepth-train adapt`, a live swap.

Steps, each timed:

1. **New rig.** ``celldepth-train simulate`` (a subprocess) makes ``--capture-scenes`` and
   ``--eval-scenes`` other scenes of a family and contrast the base never trained on (default:
   the recipe's held-out pair, celldepth.training.eval.testsets.heldout_choice) at ``--pixel-size``;
   seeds ``SeedSequence([seed, SALT, k])``, k = 0 captures, 1 evaluation.
2. **Server.** ``celldepth serve --model BASE.onnx --capture-dir WORK/captures`` with a token
   (celldepth.bench.server.ServerProcess, free loopback ports), waited for until ready.
3. **Captures.** Each capture scene with all its contacts and its pixel size, posted through the
   SDK (celldepth.client.DepthClient, method network) as a rig posts them. Once they are written,
   the capture folder is copied to ``WORK/adapt-data``, sample i in posting order named
   ``capture-{i:04d}``: capture saves every successful completion, so the scoring requests
   below land in the capture folder too, and the copy keeps the evaluation scenes out of
   adapt's data; the names make adapt's split and training order the same on every run.
4. **Before.** The evaluation scenes through ``/v1/complete`` (method network, the server's
   ensemble, and method delaunay) at each ``--counts``: a seeded subset of the scene's contacts
   (celldepth.training.data.split.choose_inputs with ``rng([seed, scene, count])``, as evaluate
   draws it),
   dense MAE against depth/ (celldepth.training.eval.evaluate.score_scene), means with 95 % paired
   bootstrap intervals over scenes (celldepth.training.eval.report.summarize). The same on the
   bright-field dev set ``--bf-data`` (frozen test sets refused).
5. **Adapt.** ``celldepth-train adapt --data WORK/adapt-data --out WORK/adapted --base BASE.pt
   --seed S [--steps N]`` (a subprocess; log in WORK/adapt.log): exit 0 = the guard accepted,
   3 = refused (then no swap and no after scores).
6. **Swap under load.** ``POST /v1/admin/model`` with the adapted model while ``--load-clients``
   threads keep posting ``/v1/complete`` (one pass, ``tta=none``, so that many overlap the
   swap) and one polls ``/readyz``: failed or malformed answers (not 200, not a finite map),
   and the ``X-Model-Version`` of every answer: the old or the new version, no new answer
   before the call began, no old answer to a request sent after the call returned or after a
   new answer came back (so never old after new on one client); ``/readyz`` 200 throughout.
7. **After.** Step 4 again, on the adapted model.

Writes OUT.json and OUT.md, prints the table and each target met or missed (targets never fail
the run). ``--scale smoke`` runs the same path on tiny scenes (tests/training/
test_adapt_loop_bench.py: about half a minute with the base of ``celldepth-train recipe
--scale smoke``). Scenes, captures, the adapted model and the logs stay in ``--work``.

    OMP_NUM_THREADS=1 python benchmarks/adapt_loop.py --base service/models/celldepth-default.pt \\
        --out benchmarks/results/adapt_loop
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import secrets
import shlex
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from celldepth.bench.server import ServerProcess
from celldepth.client import DepthClient
from celldepth.client.types import contacts_payload
from celldepth.core.dataset import Dataset
from celldepth.core.hashing import sha256_file
from celldepth.training.data.split import choose_inputs
from celldepth.training.eval import bootstrap, report, testsets
from celldepth.training.eval.evaluate import score_scene
from celldepth.training.eval.guard import refuse_test_scenes
from celldepth.training.fields import options_argv

SALT = 770011  # keeps this benchmark's scene seeds apart from every other use of --seed
REFUSED = 3  # celldepth-train adapt's exit status when the guard refuses
NPY = "application/x-npy"
# per scale: the values of the flags left unset (None: adapt's own default)
SCALES: dict[str, dict[str, Any]] = {
    "full": {
        "capture_scenes": 40,
        "eval_scenes": 20,
        "width": 640,
        "height": 480,
        "contacts": 300,
        "counts": [300, 50],
        "steps": None,
        "bf_scenes": None,
    },
    "smoke": {
        "capture_scenes": 6,
        "eval_scenes": 3,
        "width": 160,
        "height": 128,
        "contacts": 80,
        "counts": [60, 20],
        "steps": 20,  # enough for this tiny rig to pass the guard (and reach the swap)
        "bf_scenes": 2,
    },
}
TARGETS = {"improvement": 0.30, "bf_worse": 0.10, "adapt_s": 20 * 60}
GUARD_LINE = re.compile(r"^(base:|adapted:|adapted model|REFUSED:|adapt:)")


def scene_seed(seed: int, k: int) -> int:
    """Simulator seed of part ``k`` (0 captures, 1 evaluation): 31-bit, from (seed, SALT, k)."""
    return int(np.random.SeedSequence([seed, SALT, k]).generate_state(1)[0] >> 1)


def simulate(args: argparse.Namespace, out: Path, count: int, seed: int) -> list[str]:
    """``celldepth-train simulate`` of the rig into ``out``; returns its arguments."""
    argv = ["--out", str(out), "--count", str(count), "--seed", str(seed)]
    argv += ["--family", args.family, "--contrast", args.contrast, "--pixel-size", str(args.px)]
    argv += ["--width", str(args.width), "--height", str(args.height)]
    argv += ["--contacts", str(args.contacts), "--contact-strategy", "regions", "--workers", "1"]
    with open(out.parent / f"{out.name}.log", "wb") as log:
        cmd = [sys.executable, "-m", "celldepth.training.cli", "simulate", *argv]
        subprocess.run(cmd, check=True, stdout=log, stderr=subprocess.STDOUT)
    return ["celldepth-train", "simulate", *argv]


@contextlib.contextmanager
def environ(name: str, value: str) -> Iterator[None]:
    """``os.environ[name] = value`` inside the block (a subprocess started there inherits it)."""
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


def post_captures(client: DepthClient, ds: Dataset, px: float) -> int:
    """Every scene of ``ds`` with all its contacts (the CSV file as-is, kinds included) and its
    pixel size, method network; returns the number answered."""
    for name in ds.names:
        client.complete(ds.image_path(name), ds.contacts_path(name), pixel_size_um=px)
    return len(ds.names)


def wait_written(root: Path, count: int, timeout_s: float = 120.0) -> Dataset:
    """The capture dataset under ``root`` once it holds ``count`` samples (capture writes in the
    background); TimeoutError naming what was there."""
    deadline = time.monotonic() + timeout_s
    found = 0
    while time.monotonic() < deadline:
        if (root / "dataset.json").exists():
            ds = Dataset(root)
            found = len(ds)
            if found >= count:
                return ds
        time.sleep(0.2)
    raise TimeoutError(f"{root}: {found} of {count} captures written after {timeout_s:g} s")


def copy_in_posting_order(src: Dataset, dst: Path) -> list[str]:
    """Copy the capture dataset ``src`` (dataset.json, images/, contacts/) to ``dst``, sample
    ``i`` in posting order named ``capture-{i:04d}``; returns the source names in that order.

    A capture's name is the UTC time, the request id (random) and the writer's counter; the
    counter orders them as posted. Named by it, the copy gets the same split and the same
    training order on every run (adapt splits and orders by name)."""
    names = sorted(src.names, key=lambda n: int(n.rsplit("-", 1)[1]))
    for sub in ("images", "contacts"):
        (dst / sub).mkdir(parents=True)
    shutil.copy2(src.root / "dataset.json", dst / "dataset.json")
    for i, name in enumerate(names):
        image = src.image_path(name)
        shutil.copy2(image, dst / "images" / f"capture-{i:04d}{image.suffix}")
        shutil.copy2(src.contacts_path(name), dst / "contacts" / f"capture-{i:04d}.csv")
    return names


def score_set(
    client: DepthClient, ds: Dataset, names: list[str], counts: list[int], seed: int
) -> dict[str, Any]:
    """Per count and method (network, delaunay) the per-scene scores against depth/, their
    summary rows (means, × Delaunay, 95 % CIs) and the model versions that answered."""
    px = float(ds.meta.pixel_size_um)
    scores: dict[int, dict[str, list[dict[str, float]]]] = {c: {} for c in counts}
    versions: set[str] = set()
    for i, name in enumerate(names):
        gt, points = ds.depth(name), np.asarray(ds.contacts(name).points, np.float64)
        assert gt is not None, f"{ds.root}: {name} has no depth/"
        for count in counts:
            given, held = choose_inputs(points, count, np.random.default_rng([seed, i, count]))
            preds = {}
            for method in ("network", "delaunay"):
                r = client.complete(ds.image_path(name), given, pixel_size_um=px, method=method)
                preds[method] = r.depth
                if method == "network":
                    versions.add(r.model["version"])
            for method, row in score_scene(preds, gt, held).items():
                scores[count].setdefault(method, []).append(row)
    return {
        "scenes": len(names),
        "pixel_size_um": px,
        "versions": sorted(versions),
        "per_scene": {str(c): s for c, s in scores.items()},
        "rows": report.summarize(scores, seed=seed),
    }


def adapt(args: argparse.Namespace, data: Path, out: Path, log_path: Path) -> dict[str, Any]:
    """Run ``celldepth-train adapt`` on ``data``: exit status, decision, guard lines, wall s."""
    argv = ["--data", str(data), "--out", str(out), "--base", str(args.base_pt)]
    argv += ["--seed", str(args.seed), "--threads", str(args.threads)]
    if args.steps is not None:
        argv += ["--steps", str(args.steps)]
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    t0 = time.perf_counter()
    with open(log_path, "wb") as log:
        cmd = [sys.executable, "-m", "celldepth.training.cli", "adapt", *argv]
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env).returncode
    wall = time.perf_counter() - t0
    text = log_path.read_text(encoding="utf-8", errors="replace").replace("\r", "\n")
    lines = [s.strip() for s in text.splitlines() if GUARD_LINE.match(s.strip())]
    decision = {0: "accepted", REFUSED: "refused"}.get(rc, "failed")
    model = out / "celldepth-adapted.onnx"
    card = json.loads(model.with_suffix(".json").read_text()) if rc == 0 else {}
    return {
        "command": shlex.join(["celldepth-train", "adapt", *argv]),
        "exit_code": rc,
        "decision": decision,
        "messages": lines or text.strip().splitlines()[-5:],
        "wall_s": wall,
        "model": str(model) if rc == 0 else None,
        "steps": (card.get("adaptation") or {}).get("steps", args.steps),
        "heldout_mae_um": (card.get("adaptation") or {}).get("heldout_mae_um"),
    }


class Load:
    """``clients`` threads posting one frame to /v1/complete in a loop (Accept .npy, no
    retries) and one polling /readyz; every answer recorded with its send and return times."""

    def __init__(self, url: str, token: str, frame: tuple[bytes, bytes, float], clients: int):
        self.url, self.headers = url, {"Authorization": f"Bearer {token}"}
        self.frame, self.stop = frame, threading.Event()
        self.answers: list[dict[str, Any]] = []
        self.ready_polls, self.ready_failed = 0, 0
        self.threads = [threading.Thread(target=self._client, args=(k,)) for k in range(clients)]
        self.threads.append(threading.Thread(target=self._readyz))
        self._lock = threading.Lock()

    def _client(self, k: int) -> None:
        image, contacts, px = self.frame
        files = {"image": ("image", image), "contacts": ("contacts.json", contacts)}
        data = {"pixel_size_um": repr(px), "tta": "none"}
        with httpx.Client(base_url=self.url, headers=self.headers, timeout=300.0) as c:
            while not self.stop.is_set():
                sent, status, version, ok, error = time.monotonic(), None, None, False, ""
                try:
                    r = c.post("/v1/complete", files=files, data=data, headers={"Accept": NPY})
                    status, version = r.status_code, r.headers.get("x-model-version")
                    if status == 200:
                        depth = np.load(io.BytesIO(r.content))
                        ok = depth.ndim == 2 and bool(np.isfinite(depth).all())
                        error = "" if ok else f"bad map {depth.shape}"
                    else:
                        error = r.text[:200]
                except Exception as exc:  # an answer that cannot be read is a failed one
                    error = repr(exc)[:200]
                answer = {"client": k, "sent": sent, "back": time.monotonic(), "status": status}
                with self._lock:
                    self.answers.append({**answer, "version": version, "ok": ok, "error": error})

    def _readyz(self) -> None:
        with httpx.Client(base_url=self.url, timeout=10.0) as c:
            while not self.stop.is_set():
                try:
                    good = c.get("/readyz").status_code == 200
                except httpx.HTTPError:
                    good = False
                self.ready_polls += 1
                self.ready_failed += not good
                time.sleep(0.05)

    def wait_for(self, per_client: int, since: float, timeout_s: float = 600.0) -> None:
        """Block until every client has ``per_client`` answers to requests sent after ``since``
        (time.monotonic s); TimeoutError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        clients = range(len(self.threads) - 1)
        done: list[int] = []
        while time.monotonic() < deadline:
            with self._lock:
                done = [
                    sum(a["client"] == k and a["sent"] > since for a in self.answers)
                    for k in clients
                ]
            if min(done) >= per_client:
                return
            time.sleep(0.1)
        raise TimeoutError(f"load clients answered {done} (wanted {per_client} each)")


def swap_under_load(
    server: ServerProcess, token: str, model: str, frame: tuple[bytes, bytes, float], clients: int
) -> dict[str, Any]:
    """The swap to ``model`` while the load runs; counts and the version checks."""
    load = Load(server.url, token, frame, clients)
    with DepthClient(server.url, token=token, timeout=600.0) as admin:
        old = admin.model()
        for t in load.threads:
            t.start()
        try:
            load.wait_for(2, 0.0)
            t0 = time.monotonic()
            answer = admin.swap_model(model)
            t1 = time.monotonic()
            load.wait_for(2, t1)
        finally:
            load.stop.set()
            for t in load.threads:
                t.join()
        served = admin.model()
    old_v, new_v = old["version"], answer["model"]["version"]
    ans = sorted(load.answers, key=lambda a: a["sent"])
    # from here on every request must get the new model: the swap call has returned, or a
    # new answer has come back (a client sends its next request after its last answer)
    switch = min([t1, *(a["back"] for a in ans if a["version"] == new_v)])
    return {
        "old": {k: old[k] for k in ("name", "version", "sha256")},
        "new": answer["model"],
        "load_ms": answer.get("load_ms"),
        "swap_call_s": t1 - t0,
        "served_after": {k: served[k] for k in ("name", "version", "sha256")},
        "served_is_adapted": served["sha256"] == sha256_file(Path(model)),
        "clients": clients,
        "requests": len(ans),
        "during_swap": sum(a["sent"] < t1 and a["back"] > t0 for a in ans),
        "failed": sum(not a["ok"] for a in ans),
        "errors": sorted({a["error"] for a in ans if a["error"]})[:5],
        "answered_old": sum(a["version"] == old_v for a in ans),
        "answered_new": sum(a["version"] == new_v for a in ans),
        "unknown_version": sum(a["ok"] and a["version"] not in (old_v, new_v) for a in ans),
        "old_after_new": sum(a["version"] == old_v and a["sent"] > switch for a in ans),
        "new_before_swap": sum(a["version"] == new_v and a["back"] < t0 for a in ans),
        "readyz_polls": load.ready_polls,
        "readyz_not_200": load.ready_failed,
    }


def _row(result: dict[str, Any] | None, count: int, method: str) -> dict[str, Any] | None:
    """The summary row of (count, method) in a score_set result (None without one)."""
    rows = [] if result is None else result["rows"]
    return next((r for r in rows if r["count"] == count and r["method"] == method), None)


def _maes(result: dict[str, Any], count: int, method: str) -> list[float | None]:
    return [s.get("mae") for s in result["per_scene"][str(count)][method]]


def compare(
    before: dict[str, Any], after: dict[str, Any] | None, counts: list[int]
) -> dict[str, Any]:
    """Per count: network MAE after / before with its paired bootstrap 95 % CI over scenes, and
    × Delaunay after / before. A scene's Delaunay fill does not depend on the model, so the two
    ratios agree; ``delaunay_same`` checks that the fills scored the same."""
    out: dict[str, Any] = {}
    for c in counts if after is not None else []:
        b, a = _row(before, c, "network"), _row(after, c, "network")
        assert a is not None and b is not None and after is not None
        ci = bootstrap.ratio_ci(_maes(after, c, "network"), _maes(before, c, "network"))
        out[str(c)] = {
            "mae_ratio": a["mae"] / b["mae"],
            "mae_ratio_ci": list(ci) if ci else None,
            "x_delaunay_ratio": a["mae_vs_delaunay"] / b["mae_vs_delaunay"],
            "delaunay_same": _maes(before, c, "delaunay") == _maes(after, c, "delaunay"),
        }
    return out


def targets(out: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target: what it asks, the measured value (and as shown), met (True / False; None:
    not measured)."""
    rows = []
    for c in out["counts"]:
        v = out["new_rig"]["change"].get(str(c))
        gain = None if v is None else 1.0 - v["x_delaunay_ratio"]
        ok = gain is not None and gain >= TARGETS["improvement"]
        name = f"new rig: × Delaunay at {c} contacts ≥ 30 % lower"
        rows.append(_target(name, gain, ok, f"{-gain:+.1%}" if gain is not None else ""))
        bf = (out["bf_dev"] or {}).get("change", {}).get(str(c))
        worse = None if bf is None else bf["mae_ratio"] - 1.0
        ok = worse is not None and worse <= TARGETS["bf_worse"]
        name = f"bright-field dev: MAE at {c} contacts ≤ 10 % worse"
        rows.append(_target(name, worse, ok, f"{worse:+.1%}" if worse is not None else ""))
    wall = out["adapt"]["wall_s"]
    ok = wall <= TARGETS["adapt_s"]
    rows.append(_target("adapt wall time ≤ 20 min", wall, ok, f"{wall / 60:.1f} min"))
    s = out["swap"]
    keys = ("failed", "unknown_version", "old_after_new", "new_before_swap", "readyz_not_200")
    bad = None if s is None else sum(s[k] for k in keys)
    name = "swap under load: 0 failed or half-loaded answers"
    rows.append(_target(name, bad, bad == 0, f"{bad} of {s['requests']}" if s else ""))
    return rows


def _target(name: str, value: float | None, met: bool, shown: str) -> dict[str, Any]:
    met_or_none = None if value is None else bool(met)
    return {"target": name, "value": value, "shown": shown or "–", "met": met_or_none}


def table_md(before: dict[str, Any], after: dict[str, Any] | None, counts: list[int]) -> str:
    """Dense MAE and × Delaunay before / after per count and method, with 95 % CIs."""
    lines = [
        "| contacts | method | MAE µm before | MAE µm after | × Delaunay before "
        "| × Delaunay after |",
        "|---|---|---|---|---|---|",
    ]
    for c in counts:
        for method in ("network", "delaunay"):
            b, a = _row(before, c, method), _row(after, c, method)
            assert b is not None
            cells = [report.fmt_ci(b, "mae"), "–" if a is None else report.fmt_ci(a, "mae")]
            cells.append(report.fmt_ci(b, "mae_vs_delaunay", 2))
            cells.append("–" if a is None else report.fmt_ci(a, "mae_vs_delaunay", 2))
            lines.append(f"| {c} | {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _change_md(change: dict[str, Any], what: str) -> str:
    """One line: per count the network MAE after / before [95 % CI] and the change in × Delaunay."""
    parts = []
    for c, v in change.items():
        lo, hi = v["mae_ratio_ci"] or (float("nan"), float("nan"))
        parts.append(
            f"{c} contacts: network MAE × {v['mae_ratio']:.3f} [{lo:.3f}, {hi:.3f}], "
            f"× Delaunay {v['x_delaunay_ratio'] - 1:+.1%}"
        )
    return f"- {what}, after / before: " + "; ".join(parts) + "\n" if parts else ""


def report_md(out: dict[str, Any]) -> str:
    rig, base, guard = out["rig"], out["base"], out["adapt"]
    parts = [
        "# The adapt loop",
        "",
        f"New rig: family `{rig['family']}`, contrast `{rig['contrast']}`, {rig['pixel_size_um']} "
        f"µm/px, {rig['width']}×{rig['height']} px, {rig['contacts']} planned contacts "
        f"(`regions`); {rig['capture_scenes']} capture scenes (seed {rig['capture_seed']}) and "
        f"{rig['eval_scenes']} other evaluation scenes (seed {rig['eval_seed']}). Base "
        f"`{base['onnx']}` ({base['name']} {base['version']}, sha256 `{base['sha256']}`). Dense "
        "MAE against the true height, mean over scenes, through the server's `/v1/complete`; "
        "brackets: 95 % paired bootstrap interval over scenes; at a count above a scene's "
        "contacts all of them are given.",
        "",
        f"Guard: **{guard['decision']}** (exit {guard['exit_code']}, {guard['steps'] or 'default'}"
        f" steps, {guard['wall_s']:.0f} s): " + " / ".join(f"`{m}`" for m in guard["messages"]),
        "",
        f"## New rig ({rig['eval_scenes']} evaluation scenes)",
        "",
        table_md(out["new_rig"]["before"], out["new_rig"]["after"], out["counts"]),
        _change_md(out["new_rig"]["change"], "new rig"),
    ]
    bf = out["bf_dev"]
    if bf is None:
        parts += ["Bright-field dev set: not scored (no `--bf-data` folder).", ""]
    else:
        parts += [
            f"## Bright-field dev set (`{bf['data']}`, {bf['before']['scenes']} scenes)",
            "",
            table_md(bf["before"], bf["after"], out["counts"]),
            _change_md(bf["change"], "bright-field dev"),
        ]
    s = out["swap"]
    if s is None:
        parts += [f"No swap and no after scores: adapt {guard['decision']}.", ""]
    else:
        parts += [
            "## Swap under load",
            "",
            f"`POST /v1/admin/model` {s['old']['version']} → {s['new']['version']} "
            f"(load {s['load_ms']} ms, call {s['swap_call_s']:.2f} s) while {s['clients']} "
            f"clients posted `/v1/complete` (tta none): {s['requests']} requests, "
            f"{s['during_swap']} overlapping the call; failed or malformed {s['failed']}; "
            f"answered by the old model {s['answered_old']}, by the new {s['answered_new']}, "
            f"by another {s['unknown_version']}; old after new {s['old_after_new']}; new before "
            f"the swap {s['new_before_swap']}; `/readyz` not 200 in {s['readyz_not_200']} of "
            f"{s['readyz_polls']} polls; `/v1/model` afterwards serves the adapted file: "
            f"{s['served_is_adapted']}.",
            "",
        ]
    parts += ["## Wall time", "", "| step | s |", "|---|---|"]
    parts += [f"| {k} | {v:.1f} |" for k, v in out["wall_s"].items()]
    parts += ["", "## Targets", "", "| target | value | met |", "|---|---|---|"]
    for t in out["targets"]:
        met = {True: "met", False: "missed", None: "not measured"}[t["met"]]
        parts.append(f"| {t['target']} | {t['shown']} | {met} |")
    parts += ["", "Reproduce:", "", "    " + out["command"], ""]
    return "\n".join(parts)


def parse(argv: list[str] | None) -> argparse.Namespace:
    """The options (``argv`` None: the process's own) with the scale's values filled in and
    ``command``, their command line."""
    family, contrast, _ = testsets.heldout_choice()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scale", choices=tuple(SCALES), default="full")
    p.add_argument(
        "--base",
        type=Path,
        default=Path("service/models/celldepth-default.pt"),
        help="the base's NAME.pt (or NAME.onnx); both files must exist",
    )
    p.add_argument("--capture-scenes", type=int)
    p.add_argument("--eval-scenes", type=int)
    p.add_argument("--pixel-size", dest="px", type=float, default=0.4, help="the rig's µm/px")
    p.add_argument("--family", default=family, help="scene family (default: the held-out one)")
    p.add_argument("--contrast", default=contrast, help="contrast (default: the held-out one)")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--contacts", type=int, help="planned contacts per scene")
    p.add_argument("--counts", type=int, nargs="+", help="contacts given when scoring")
    p.add_argument("--seed", type=int, default=0, help="scene seeds, scoring draws, adapt --seed")
    p.add_argument("--steps", type=int, help="adapt --steps (default: adapt's own)")
    p.add_argument("--bf-data", type=Path, help="bright-field dev set (default: data/bench-bf)")
    p.add_argument("--bf-scenes", type=int, help="its first N scenes (default: all)")
    p.add_argument("--load-clients", type=int, default=2, help="clients posting during the swap")
    p.add_argument("--threads", type=int, default=1, help="server ORT and adapt torch threads")
    p.add_argument("--work", type=Path, default=Path("runs/adapt-loop"), help="scenes, captures")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/adapt_loop"))
    args = p.parse_args(argv)
    words = options_argv(p, args, {"px": "--pixel-size"})
    command = shlex.join(["python", "benchmarks/adapt_loop.py", *words])
    for key, value in SCALES[args.scale].items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    args.base_pt, args.base_onnx = args.base.with_suffix(".pt"), args.base.with_suffix(".onnx")
    for path in (args.base_pt, args.base_onnx):
        if not path.is_file():
            p.error(f"--base: {path} is missing (celldepth-train export writes NAME.onnx + .pt)")
    if args.bf_data is None and Path("data/bench-bf").is_dir():
        args.bf_data = Path("data/bench-bf")
    if args.bf_data is not None:
        refuse_test_scenes(args.bf_data, "adapt_loop --bf-data")
    args.command = command
    return args


class Timer:
    """Wall seconds of named steps, in order."""

    def __init__(self) -> None:
        self.s: dict[str, float] = {}

    @contextlib.contextmanager
    def step(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.s[name] = time.perf_counter() - t0


def make_rig(args: argparse.Namespace, rig: Path) -> dict[str, Any]:
    """Simulate the capture and the evaluation scenes under ``rig``; the rig's definition."""
    seeds = scene_seed(args.seed, 0), scene_seed(args.seed, 1)
    commands = [
        simulate(args, rig / "captures", args.capture_scenes, seeds[0]),
        simulate(args, rig / "eval", args.eval_scenes, seeds[1]),
    ]
    keys = ("family", "contrast", "width", "height", "contacts", "capture_scenes", "eval_scenes")
    return {
        **{k: getattr(args, k) for k in keys},
        "pixel_size_um": args.px,
        "capture_seed": seeds[0],
        "eval_seed": seeds[1],
        "simulate": [shlex.join(c) for c in commands],
    }


def load_frame(ds: Dataset, px: float) -> tuple[bytes, bytes, float]:
    """(image file bytes, contacts JSON bytes, µm/px) of the first scene of ``ds``."""
    name = ds.names[0]
    body, _ = contacts_payload(np.asarray(ds.contacts(name).points, np.float64))
    return ds.image_path(name).read_bytes(), body, px


def run_loop(args: argparse.Namespace, timer: Timer) -> dict[str, Any]:
    """Steps 2-7 of the module docstring against one server; the measured parts."""
    work = args.work
    eval_ds = Dataset(work / "rig" / "eval")
    bf = None if args.bf_data is None else Dataset(args.bf_data)
    bf_names = [] if bf is None else bf.names[: args.bf_scenes or None]
    token = secrets.token_urlsafe(16)
    server = ServerProcess(args.base_onnx, 1, args.threads, max(2, args.load_clients), 2048**2)
    server.flags["capture_dir"] = str(work / "captures")
    out: dict[str, Any] = {"swap": None, "after": None, "bf_after": None}
    with contextlib.ExitStack() as stack:
        with timer.step("server_start"), environ("CELLDEPTH_API_TOKEN", token):
            stack.enter_context(server)
        stack.callback(lambda: (work / "serve.log").write_text(server.log()))
        client = stack.enter_context(DepthClient(server.url, token=token, timeout=600.0))
        out["served"] = client.model()

        def bf_scores() -> dict[str, Any] | None:
            return None if bf is None else score_set(client, bf, bf_names, args.counts, args.seed)

        with timer.step("capture_post"):
            posted = post_captures(client, Dataset(work / "rig" / "captures"), args.px)
            captured = wait_written(work / "captures", posted)
            names = copy_in_posting_order(captured, work / "adapt-data")
        out["captures"] = {
            "posted": posted,
            "written": len(captured),
            "pixel_size_um": float(captured.meta.pixel_size_um),
            "adapt_data": str(work / "adapt-data"),
            "names_in_posting_order": names,
        }
        with timer.step("score_rig_before"):
            out["before"] = score_set(client, eval_ds, eval_ds.names, args.counts, args.seed)
        with timer.step("score_bf_before"):
            out["bf_before"] = bf_scores()
        out["adapt"] = adapt(args, work / "adapt-data", work / "adapted", work / "adapt.log")
        timer.s["adapt"] = out["adapt"]["wall_s"]
        if out["adapt"]["decision"] == "accepted":
            with timer.step("swap_under_load"):
                frame = load_frame(eval_ds, args.px)
                model = str(Path(out["adapt"]["model"]).resolve())  # on the server's disk
                out["swap"] = swap_under_load(server, token, model, frame, args.load_clients)
            with timer.step("score_rig_after"):
                out["after"] = score_set(client, eval_ds, eval_ds.names, args.counts, args.seed)
            with timer.step("score_bf_after"):
                out["bf_after"] = bf_scores()
    out["server_flags"] = server.flags
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    for sub in ("rig", "captures", "adapt-data", "adapted"):  # this script's own folders
        shutil.rmtree(args.work / sub, ignore_errors=True)
    (args.work / "rig").mkdir(parents=True)
    timer = Timer()
    with timer.step("simulate"):
        rig = make_rig(args, args.work / "rig")
    got = run_loop(args, timer)
    served = got["served"]
    out: dict[str, Any] = {
        "command": args.command,
        "rig": rig,
        "base": {
            "onnx": str(args.base_onnx),
            "pt": str(args.base_pt),
            "name": served["name"],
            "version": served["version"],
            "sha256": sha256_file(args.base_onnx),
            "served_sha256": served["sha256"],
            "weights_sha256": sha256_file(args.base_pt),
        },
        "server_flags": got["server_flags"],
        "captures": got["captures"],
        "counts": args.counts,
        "seed": args.seed,
        "adapt": got["adapt"],
        "new_rig": {
            "before": got["before"],
            "after": got["after"],
            "change": compare(got["before"], got["after"], args.counts),
        },
        "bf_dev": None,
        "swap": got["swap"],
        "wall_s": timer.s,
    }
    if got["bf_before"] is not None:
        out["bf_dev"] = {
            "data": str(args.bf_data),
            "before": got["bf_before"],
            "after": got["bf_after"],
            "change": compare(got["bf_before"], got["bf_after"], args.counts),
        }
    out["targets"] = targets(out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(out, indent=1) + "\n")
    text = report_md(out)
    args.out.with_suffix(".md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
