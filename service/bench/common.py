"""Shared pieces of ``celldepth bench``: a synthetic rig frame, timing statistics, machine facts.

No torch and no training/ imports: the suite runs wherever the service runs.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

HEIGHT, WIDTH = 480, 640
CONTACT_COUNTS = (50, 300, 1000)


@dataclass
class Frame:
    """One synthetic rig frame: PNG bytes of a uint8 (H, W) image, its height map (µm) and
    contacts (N, 3) float64 x, y, height_um at integer pixels, as JSON bytes too."""

    png: bytes
    image: np.ndarray
    height: np.ndarray
    points: np.ndarray
    contacts_json: bytes


def synthetic_frame(
    n_contacts: int, seed: int = 0, shape: tuple[int, int] = (HEIGHT, WIDTH)
) -> Frame:
    """Smooth 0–6 µm bumps; the image shows their Laplacian plus camera-like noise, so the
    PNG compresses like a real 8-bit microscope frame (~0.2 MB at 640×480)."""
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(shape).astype(np.float32)
    field = cv2.GaussianBlur(noise, (0, 0), 12.0)
    height = np.clip(field / (field.std() + 1e-6), 0.0, None).astype(np.float32) * 2.0
    lap = cv2.Laplacian(height, cv2.CV_32F)
    image = np.clip(128 + 400 * lap + rng.normal(0, 4, shape), 0, 255).astype(np.uint8)
    flat = rng.choice(shape[0] * shape[1], size=n_contacts, replace=False)
    xs, ys = flat % shape[1], flat // shape[1]
    z = height[ys, xs] + rng.normal(0.0, 0.05, n_contacts)
    points = np.stack([xs, ys, z], axis=1).astype(np.float64)
    items = [{"x": float(x), "y": float(y), "height_um": round(float(h), 4)} for x, y, h in points]
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("cv2.imencode failed")
    return Frame(buf.tobytes(), image, height, points, json.dumps(items).encode())


def stats(times_ms: list[float]) -> dict[str, float]:
    """median, p95, p99, mean, min, max (ms) and n of a list of durations in ms."""
    if not times_ms:
        return {"n": 0}
    arr = np.asarray(times_ms, dtype=np.float64)
    return {
        "n": len(times_ms),
        "median": round(float(np.median(arr)), 3),
        "p95": round(float(np.percentile(arr, 95)), 3),
        "p99": round(float(np.percentile(arr, 99)), 3),
        "mean": round(float(arr.mean()), 3),
        "min": round(float(arr.min()), 3),
        "max": round(float(arr.max()), 3),
    }


def time_ms(fn: Callable[[], object], runs: int, warmup: int = 3) -> dict[str, float]:
    """stats() of wall time of ``fn`` over ``runs`` calls after ``warmup`` calls, plus the
    median process CPU time (less disturbed by other processes on a shared machine)."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(runs):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - w0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
    out: dict[str, float] = stats(wall)
    out["cpu_median"] = round(statistics.median(cpu), 3)
    return out


def loadavg() -> list[float]:
    """1, 5 and 15 minute load averages."""
    return [round(v, 2) for v in os.getloadavg()]


def _cpu_model() -> str:
    """The CPU architecture (e.g. x86_64); results name no machine, the flags tell its class."""
    return platform.machine() or "unknown"


def _cpu_flags() -> list[str]:
    wanted = ("avx2", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_int8")
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[1].split())
                    return [f for f in wanted if f in have]
    except OSError:
        pass
    return []


def machine() -> dict[str, Any]:
    """CPU architecture and flags, cores (machine and process affinity), memory, versions, load."""
    from celldepth.settings import available_cores

    try:
        import onnxruntime as ort

        ort_version = ort.__version__
    except ImportError:  # pragma: no cover - the service always has it
        ort_version = "missing"
    mem_gb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 1e9
    return {
        "cpu_model": _cpu_model(),
        "cpu_flags": _cpu_flags(),
        "cores_machine": os.cpu_count(),
        "cores_available": available_cores(),
        "memory_gb": round(mem_gb, 1),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "onnxruntime": ort_version,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS", "unset"),
        "load_average": loadavg(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
