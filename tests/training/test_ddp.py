"""DDP smoke test: two CPU processes with the gloo backend run a tiny training epoch."""

from __future__ import annotations

import argparse
import json
import os
import socket
from pathlib import Path

import torch
import torch.multiprocessing as mp

from tests.training.tiny_scenes import write_dataset


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _worker(rank: int, world: int, port: int, data: str, out: str) -> None:
    os.environ.update(
        {
            "RANK": str(rank),
            "WORLD_SIZE": str(world),
            "LOCAL_RANK": str(rank),
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
        }
    )
    torch.set_num_threads(1)
    from celldepth.training.loop import train

    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    args = parser.parse_args(
        [
            "--data",
            data,
            "--out",
            out,
            "--model-width",
            "8",
            "--epochs",
            "1",
            "--batch-size",
            "2",
            "--crop",
            "64",
            "--samples-per-epoch",
            "8",
            "--num-workers",
            "0",
            "--val-fraction",
            "0.25",
        ]
    )
    assert train.run(args) == 0


def test_two_process_gloo_epoch(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "data", count=4, seed=1)
    out = tmp_path / "run"
    mp.spawn(_worker, args=(2, _free_port(), str(data), str(out)), nprocs=2, join=True)
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 1  # rank 0 alone logs
    record = json.loads(lines[0])
    assert record["step"] == 2  # 8 samples / (batch 2 × 2 processes)
    assert (out / "last.pt").exists()
