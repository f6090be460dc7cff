"""What the σ output costs a request: the same network served with and without it.

``python benchmarks/uncertainty_cost.py [--model service/models/celldepth-default.onnx]
[--runs 30] [--threads 2] [--out benchmarks/results/uncertainty_cost]``

The model must have the ``uncertainty`` output (a σ head). A depth-only copy is cut from the
same graph (``onnx.utils.Extractor``: the nodes that ``depth`` needs, metadata kept, the
``outputs`` entry dropped), so both servers run the same weights and the difference is the
σ head's convolution, its upsampling and the σ map's calibration and encoding. Two real
``celldepth serve`` processes (celldepth.bench.server.ServerProcess), one worker each, answer
``POST /v1/complete`` with a 640×480 PNG frame and 300 contacts (celldepth.bench.common); the
variants take turns call by call, so a shared machine's load drift hits all alike:

- ``depth-only``: the cut model, ``Accept: application/x-npy`` (the map alone);
- ``with-sigma-npy``: the full model, npy (σ computed, calibrated, not sent);
- ``with-sigma-npz``: the full model, ``application/x-npz`` (depth and σ sent).

Prints and writes the medians (ms, client side, answer decoded) and the ratio of each to
``depth-only``; the target is ``with-sigma-npz`` ≤ 1.10 × ``depth-only``. A number, never a
test assertion.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import onnx
import onnx.utils

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from celldepth.bench.common import stats, synthetic_frame  # noqa: E402
from celldepth.bench.server import NPY, NPZ, ServerProcess, rest_caller, take_turns  # noqa: E402
from celldepth.training.fields import options_argv  # noqa: E402

TARGET_RATIO = 1.10
DEPTH, SIGMA = "depth", "uncertainty"


def depth_only_copy(model_path: Path, out: Path) -> Path:
    """``model_path`` cut to the nodes its ``depth`` output needs, metadata kept except the
    ``outputs`` list (the engine then finds no σ head). Returns ``out``."""
    model = onnx.load(str(model_path))
    outputs = [o.name for o in model.graph.output]
    if SIGMA not in outputs:
        raise SystemExit(f"--model: {model_path} has no {SIGMA!r} output (no σ head)")
    inputs = [i.name for i in model.graph.input]
    cut = onnx.utils.Extractor(model).extract_model(inputs, [DEPTH])
    for prop in model.metadata_props:
        if prop.key != "outputs":
            cut.metadata_props.add(key=prop.key, value=prop.value)
    onnx.save(cut, str(out))
    return out


def measure(model: Path, runs: int, threads: int, warmup: int = 3) -> dict[str, Any]:
    """Medians per variant (ms) and their ratio to ``depth-only``."""
    frame = synthetic_frame(300, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        cut = depth_only_copy(model, Path(tmp) / "depth-only.onnx")
        with (
            ServerProcess(model, 1, threads, 1, 4_000_000) as full,
            ServerProcess(cut, 1, threads, 1, 4_000_000) as plain,
            httpx.Client(base_url=full.url, timeout=60.0) as c_full,
            httpx.Client(base_url=plain.url, timeout=60.0) as c_plain,
        ):
            variants: dict[str, Callable[[], object]] = {
                "depth-only": rest_caller(c_plain, frame, NPY),
                "with-sigma-npy": rest_caller(c_full, frame, NPY),
                "with-sigma-npz": rest_caller(c_full, frame, NPZ),
            }
            times, _ = take_turns(variants, runs, warmup)
    res = {name: stats(t) for name, t in times.items()}
    base = res["depth-only"]["median"]
    for row in res.values():
        row["ratio_to_depth_only"] = round(row["median"] / base, 3)
    return res


def markdown(res: dict[str, Any], command: str, model: Path) -> str:
    ratio = res["with-sigma-npz"]["ratio_to_depth_only"]
    met = "met" if ratio <= TARGET_RATIO else "missed"
    lines = [
        "# The uncertainty output's cost",
        "",
        f"Command: `{command}`. Model `{model.name}`; machine {platform.machine()}, "
        f"{res['cores']} cores. REST `/v1/complete`, 640×480 PNG, 300 contacts, one client, "
        f"{res['depth-only']['n']} calls per variant taken in turns.",
        "",
        "| variant | median ms | p95 ms | × depth-only |",
        "|---|---|---|---|",
    ]
    for name in ("depth-only", "with-sigma-npy", "with-sigma-npz"):
        row = res[name]
        lines.append(
            f"| {name} | {row['median']:.1f} | {row['p95']:.1f} | "
            f"{row['ratio_to_depth_only']:.3f} |"
        )
    lines += ["", f"Target: with-sigma-npz ≤ {TARGET_RATIO:.2f} × depth-only: {met} ({ratio:.3f})."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=Path("service/models/celldepth-default.onnx"))
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--threads", type=int, default=2, help="ORT intra-op threads per server")
    p.add_argument("--out", type=Path, help="write OUT.json and OUT.md")
    args = p.parse_args(argv)
    res: dict[str, Any] = measure(args.model, args.runs, args.threads)
    res["cores"] = len(os.sched_getaffinity(0))
    command = shlex.join(["python", "benchmarks/uncertainty_cost.py", *options_argv(p, args)])
    text = markdown(res, command, args.model)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.with_suffix(".json").write_text(json.dumps(res, indent=1) + "\n")
        args.out.with_suffix(".md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
