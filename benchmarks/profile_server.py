"""Where a loaded server's time goes: py-spy samples a real ``celldepth serve`` under load.

Starts the server as ``celldepth bench`` does, drives it with C closed-loop REST clients
(300 contacts, npy answers) for D seconds while ``py-spy record --native`` samples every
thread, then prints the share of samples per stage (by the innermost frame of ours or of a
known library) and the top self-time functions. Needs py-spy (dev extra) and ptrace rights.

    python benchmarks/profile_server.py --model M.onnx [--clients 2] [--seconds 20]
        [--out benchmarks/results/profile.txt]
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from celldepth.bench.common import loadavg, synthetic_frame
from celldepth.bench.load import run_level
from celldepth.bench.server import ServerProcess

# first matching marker (searched from the innermost frame outwards) names the stage
STAGES = (
    ("InferenceSession.run", "onnx inference"),
    ("onnxruntime", "onnx inference"),  # ORT pool threads: native frames only
    ("global_fill", "global fill"),
    ("local_spread", "local spread"),
    ("normalize_image", "normalize"),
    ("decode_image", "image decode"),
    ("validate (service/core/contacts", "contact validation"),
    ("parse_contacts", "contact parsing"),
    ("encode_npy", "encode answer"),
    ("multipart", "multipart parsing"),
    ("grpc", "grpc"),
    ("uvicorn", "http server"),
    ("starlette", "http framework"),
    ("fastapi", "http framework"),
    ("PyThread_acquire_lock", "idle (waiting)"),
    ("select", "idle (poll/select)"),
    ("epoll", "idle (poll/select)"),
    ("wait (threading", "idle (waiting)"),
)


def classify(stack: list[str]) -> str:
    for frame in reversed(stack):
        for marker, stage in STAGES:
            if marker in frame:
                return stage
    return "other"


def summarize(raw: str, top: int = 15) -> str:
    """Stage shares and top self-time frames of py-spy's collapsed ('raw') output."""
    stages: collections.Counter[str] = collections.Counter()
    leaves: collections.Counter[str] = collections.Counter()
    other: collections.Counter[str] = collections.Counter()
    for line in raw.splitlines():
        stack_text, _, count = line.rpartition(" ")
        if not count.isdigit():
            continue
        stack = stack_text.split(";")
        stage = classify(stack)
        stages[stage] += int(count)
        if stage == "other":
            other[" < ".join(f.split(" (")[0] for f in stack[-3:][::-1])] += int(count)
        leaves[stack[-1]] += int(count)
    total = sum(stages.values()) or 1
    lines = [f"{total} samples of running threads (py-spy without --idle)", "", "by stage:"]
    lines += [f"  {100 * n / total:5.1f}%  {name}" for name, n in stages.most_common()]
    lines += ["", "top self time:"]
    lines += [f"  {100 * n / total:5.1f}%  {name[:110]}" for name, n in leaves.most_common(top)]
    lines += ["", "top 'other' stacks (innermost first):"]
    lines += [f"  {100 * n / total:5.1f}%  {name[:110]}" for name, n in other.most_common(8)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--clients", type=int, default=2)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, help="also write the summary here")
    args = p.parse_args(argv)
    frame = synthetic_frame(300)
    with (
        ServerProcess(args.model, args.workers, args.threads, 4 * args.workers, 2048**2) as srv,
        tempfile.TemporaryDirectory() as tmp,
    ):
        assert srv.proc is not None
        raw = Path(tmp) / "raw.txt"
        cmd = [
            str(Path(sys.executable).with_name("py-spy")),
            "record",
            "--pid",
            str(srv.proc.pid),
            "--duration",
            str(round(args.seconds)),
        ]
        cmd += ["--native", "--threads", "--format", "raw", "--output", str(raw)]
        spy = threading.Thread(target=subprocess.run, args=(cmd,), kwargs={"check": True})
        spy.start()
        level = run_level(srv, frame, args.clients, args.seconds, 100000)
        spy.join()
        text = summarize(raw.read_text())
    head = (
        f"py-spy of celldepth serve: {args.clients} clients, {args.seconds:g} s, "
        f"workers {args.workers}, threads {args.threads}; {level['throughput_per_s']} req/s, "
        f"p50 {level['latency_ok_ms'].get('median')} ms; load average {loadavg()}\n"
    )
    print(head + text)
    if args.out:
        args.out.write_text(head + text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
