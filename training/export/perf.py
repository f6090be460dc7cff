"""Network cost figures: realistic inputs, FLOP count, ONNX Runtime latency.

Used by ``celldepth-train export`` (parity inputs and the printed figures) and by benchmarks.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from celldepth.core import preprocess
from celldepth.runtime.session import open_session
from celldepth.training.sim.simulate import SceneConfig, simulate_scene

CONTACTS_PER_PIXEL = 300 / (480 * 640)  # the paper's density: ~300 contacts per frame


def _simulated(
    size: tuple[int, int], rng: np.random.Generator, pixel_size_um: float
) -> tuple[np.ndarray, np.ndarray]:
    """(image uint8, height µm) from the synthetic rig."""
    scene = simulate_scene(
        SceneConfig(height=size[0], width=size[1], pixel_size_um=pixel_size_um), rng
    )
    return scene.image, scene.height


def inputs_for(
    size: tuple[int, int],
    rng: np.random.Generator,
    pixel_size_um: float = 0.293,
    tip_diameter_um: float = 0.5,
) -> dict[str, np.ndarray]:
    """Realistic network inputs (1, 1, H, W) float32: a simulated scene with contacts at the
    paper's density."""
    image, height = _simulated(size, rng, pixel_size_um)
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
) -> list[float]:
    """``runs`` wall times (ms) of one ORT run on realistic inputs of ``size`` after
    ``warmup`` runs, the ORT session opened as the service opens it (celldepth.runtime.session)."""
    session = open_session(model, threads)
    feeds = inputs_for(size, np.random.default_rng(seed))
    for _ in range(warmup):
        session.run(None, feeds)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        session.run(None, feeds)
        times.append((time.perf_counter() - t0) * 1000)
    return times


def median_p95(times: list[float]) -> tuple[float, float]:
    """(median, p95) of run times (ms), e.g. of :func:`run_times_ms`."""
    return float(np.median(times)), float(np.percentile(times, 95))
