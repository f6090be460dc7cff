"""Network cost figures: realistic inputs, FLOP count, ONNX Runtime latency.

Used by ``celldepth-train export`` (parity inputs and the printed figures) and by benchmarks.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from service.core import preprocess
from service.runtime.session import open_session

CONTACTS_PER_PIXEL = 300 / (480 * 640)  # the paper's density: ~300 contacts per frame


def _simulated(
    size: tuple[int, int], rng: np.random.Generator, pixel_size_um: float
) -> tuple[np.ndarray, np.ndarray]:
    """(image uint8, height µm) from the synthetic rig."""
    from training.sim.simulate import SceneConfig, simulate_scene

    scene = simulate_scene(
        SceneConfig(height=size[0], width=size[1], pixel_size_um=pixel_size_um), rng
    )
    return scene.image, scene.height


def _smooth_field(size: tuple[int, int], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Fallback scene: smooth random bumps (0–5 µm) and an image that shows their edges."""
    import cv2

    noise = rng.standard_normal(size).astype(np.float32)
    field = cv2.GaussianBlur(noise, (0, 0), 12.0)
    height = np.clip(field / (field.std() + 1e-6), 0.0, None) * 2.0
    lap = cv2.Laplacian(height, cv2.CV_32F)
    image = np.clip(128 + 400 * lap + rng.normal(0, 3, size), 0, 255).astype(np.uint8)
    return image, height.astype(np.float32)


def inputs_for(
    size: tuple[int, int],
    rng: np.random.Generator,
    pixel_size_um: float = 0.293,
    tip_diameter_um: float = 0.5,
) -> dict[str, np.ndarray]:
    """Realistic network inputs (1, 1, H, W) float32: a simulated scene (or a smooth random
    field if the simulator is unavailable) with contacts at the paper's density."""
    try:
        image, height = _simulated(size, rng, pixel_size_um)
    except ImportError:
        image, height = _smooth_field(size, rng)
    h, w = size
    n = max(round(CONTACTS_PER_PIXEL * h * w), 8)
    xs, ys = rng.integers(0, w, n), rng.integers(0, h, n)
    z = height[ys, xs] + rng.normal(0.0, 0.05, n)
    points = np.stack([xs, ys, z], axis=1).astype(np.float64)
    return preprocess.network_inputs(image, points, tip_diameter_um, pixel_size_um)


def gflops(net: nn.Module, size: tuple[int, int]) -> float:
    """FLOPs (2 per multiply-add, as FlopCounterMode counts) of one forward at (H, W), in 1e9."""
    args = [torch.zeros(1, 1, *size) for _ in range(4)]
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net.eval()(*args)
    return float(counter.get_total_flops()) / 1e9


def run_times_ms(
    model: str | bytes,
    size: tuple[int, int] = (480, 640),
    threads: int = 2,
    runs: int = 10,
    warmup: int = 3,
    seed: int = 0,
    clock: Callable[[], float] = time.perf_counter,
) -> list[float]:
    """``runs`` times (ms, by ``clock``) of one ORT run on realistic inputs of ``size`` after
    ``warmup`` runs, the ORT session opened as the service opens it (service.runtime.session)."""
    session = open_session(model, threads)
    feeds = inputs_for(size, np.random.default_rng(seed))
    for _ in range(warmup):
        session.run(None, feeds)
    times = []
    for _ in range(runs):
        t0 = clock()
        session.run(None, feeds)
        times.append((clock() - t0) * 1000)
    return times


def median_p95(times: list[float]) -> tuple[float, float]:
    """(median, p95) of run times (ms), e.g. of :func:`run_times_ms`."""
    return float(np.median(times)), float(np.percentile(times, 95))


def cpu_ms_one_thread(
    model: str | bytes, size: tuple[int, int] = (480, 640), runs: int = 10, seed: int = 0
) -> float:
    """Median CPU time (ms) of one single-threaded ORT run: robust to other processes' load
    (wall time on a shared machine is not); two threads take roughly half of it."""
    return float(np.median(run_times_ms(model, size, 1, runs, 1, seed, time.thread_time)))


def main(argv: list[str] | None = None) -> int:
    """``python -m training.export.perf MODEL.onnx [--threads 2]``: latency figures at 640×480."""
    import argparse
    import os

    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("model", help="ONNX model path")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=30)
    args = p.parse_args(argv)
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    med, p95 = median_p95(run_times_ms(args.model, threads=args.threads, runs=args.runs))
    print(f"ORT 640x480, {args.threads} threads: median {med:.1f} ms, p95 {p95:.1f} ms (wall)")
    print(f"ORT 640x480, 1 thread: {cpu_ms_one_thread(args.model):.1f} ms CPU time (median)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
