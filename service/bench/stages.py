"""In-process stage timings of one /v1/complete at 640×480: what the engine does, step by step.

Each stage is timed alone (median / p95 over ``runs`` after warm-up) on the same synthetic
frame, then the whole ``Engine.complete`` (network and delaunay) for comparison.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from celldepth.bench.common import CONTACT_COUNTS, Frame, synthetic_frame, time_ms
from celldepth.core import augment, contacts, imageio, preprocess
from celldepth.core.dataset import DEFAULT_PIXEL_SIZE_UM, DEFAULT_TIP_DIAMETER_UM
from celldepth.core.depthio import encode_f32_b64
from celldepth.engine import CompleteRequest, Engine
from celldepth.runtime.session import open_session
from celldepth.settings import Settings


def make_engine(model: Path, threads: int, workers: int = 1) -> Engine:
    """A warm in-process engine over ``model`` (ORT ``threads`` intra-op threads)."""
    engine = Engine(Settings(model=model, threads=threads, workers=workers, grpc_port=-1))
    engine.load()
    engine.warm_up()
    return engine


def _stage_fns(frame: Frame, engine: Engine) -> dict[str, Callable[[], object]]:
    predictor = engine.model.predictor
    assert predictor is not None, "stage timings need a network model"
    card, session = predictor.card, predictor.session
    shape = frame.image.shape[:2]
    pts = frame.points
    tip, px = card.tip_diameter_um, card.pixel_size_um
    parsed = contacts.parse_contacts(frame.contacts_json)
    feeds, _ = preprocess.pad_inputs(
        preprocess.network_inputs(frame.image, pts, tip, px), card.pad_multiple
    )
    depth = augment.global_fill(pts, shape)
    return {
        "decode_png": lambda: imageio.decode_image(frame.png),
        "parse_contacts": lambda: contacts.parse_contacts(frame.contacts_json),
        "validate": lambda: contacts.validate(parsed, shape),
        "normalize": lambda: preprocess.normalize_image(frame.image),
        "local_spread": lambda: augment.local_spread(
            pts, shape, tip_diameter_um=tip, pixel_size_um=px
        ),
        "global_fill": lambda: augment.global_fill(pts, shape),
        "onnx_inference": lambda: session.run(["depth"], feeds),
        "encode_npy": lambda: imageio.encode_npy(depth),
        "encode_json_b64": lambda: encode_f32_b64(depth),
        "encode_png16": lambda: imageio.encode_png16(depth),
        "encode_tiff_f32": lambda: imageio.encode_tiff_f32(depth),
    }


def _engine_fn(
    engine: Engine, frame: Frame, method: str | None, folds: int | None
) -> Callable[[], object]:
    req = CompleteRequest(
        image=frame.png,
        contacts=frame.contacts_json,
        method=method,
        request_id="bench",
        folds=folds,
    )
    return lambda: engine.complete(req, engine.model)


# engine totals: the one-pass answers (folds 0) and the default, method=auto with the self-check
ENGINE_ROWS = {"network": ("network", 0), "delaunay": ("delaunay", 0), "auto": (None, None)}


def stage_timings(
    engine: Engine, runs: int, counts: tuple[int, ...] = CONTACT_COUNTS, seed: int = 0
) -> dict[str, Any]:
    """{contacts: {stage: stats}} for each contact count, plus engine totals per method."""
    out: dict[str, Any] = {}
    for n in counts:
        frame = synthetic_frame(n, seed)
        rows = {name: time_ms(fn, runs) for name, fn in _stage_fns(frame, engine).items()}
        for name, (method, folds) in ENGINE_ROWS.items():
            fn = _engine_fn(engine, frame, method, folds)
            rows[f"engine_complete_{name}"] = time_ms(fn, runs)
        out[str(n)] = rows
    return out


def inference_variants(model: Path, runs: int, seed: int = 0) -> list[dict[str, Any]]:
    """ORT levers at 640×480, one caller: intra-op threads × optimization level × spinning."""
    feeds = feeds_640x480(seed)
    rows = []
    for threads in (1, 2):
        for level in ("basic", "extended", "all"):
            for spin in (True, False):
                session = open_session(model, threads, level=level, spinning=spin)
                res = time_ms(partial(session.run, ["depth"], feeds), runs)
                rows.append({"threads": threads, "level": level, "spinning": spin, **res})
    return rows


def _throughput(session: Any, feeds: dict[str, np.ndarray], callers: int, runs: int) -> float:
    """Inference runs per second with ``callers`` threads sharing ``session``."""
    call = partial(session.run, ["depth"], feeds)
    with ThreadPoolExecutor(callers) as pool:
        list(pool.map(lambda _i: call(), range(callers * 2)))
        t0 = time.perf_counter()
        list(pool.map(lambda _i: call(), range(runs)))
        return runs / (time.perf_counter() - t0)


def concurrent_inference(model: Path, runs: int, seed: int = 0) -> list[dict[str, Any]]:
    """Throughput of one shared ORT session under 1 or 2 concurrent callers (the engine's
    ``workers``) for each intra-op thread count and spinning setting."""
    feeds = feeds_640x480(seed)
    rows = []
    for threads in (1, 2):
        for spin in (True, False):
            session = open_session(model, threads, spinning=spin)
            for callers in (1, 2):
                per_s = _throughput(session, feeds, callers, runs)
                rows.append(
                    {
                        "threads": threads,
                        "spinning": spin,
                        "callers": callers,
                        "runs": runs,
                        "per_s": round(per_s, 2),
                        "ms_per_run": round(1000 / per_s, 2),
                    }
                )
    return rows


def feeds_640x480(seed: int = 0) -> dict[str, np.ndarray]:
    """Padded network inputs of the synthetic 640×480 frame with 300 contacts."""
    frame = synthetic_frame(300, seed)
    feeds, _ = preprocess.pad_inputs(
        preprocess.network_inputs(
            frame.image, frame.points, DEFAULT_TIP_DIAMETER_UM, DEFAULT_PIXEL_SIZE_UM
        )
    )
    return feeds
