"""Where a training step's time goes (benchmarks/train_step.py): per op and per part.

- :func:`top_ops`: torch.profiler's ops by self time (wall: on a shared machine it includes the
  time the process waited for a core);
- :func:`cpu_ops`: each aten op's own process CPU time, taken around every op by a
  ``TorchDispatchMode`` (what the op itself cost, whatever else runs on the machine);
- :func:`part_times`: each part of the network (its top-level modules, every deformable conv
  and SPP block) alone, forward + backward on the inputs it gets in the step, CPU ms.
"""

from __future__ import annotations

import contextlib
import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import torch
from torch import Tensor, nn
from torch.profiler import ProfilerActivity, profile
from torch.utils._python_dispatch import TorchDispatchMode

from benchmarks.train_step_setup import BenchRunner, reference_paths
from celldepth.training.data.samples import MAP_KEYS
from celldepth.training.modeling import blocks, deform


def top_ops(fn: Callable[[], None], steps: int, top: int = 15) -> list[dict[str, Any]]:
    """torch.profiler over ``steps`` calls: the ``top`` ops by self time (ms per step)."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            fn()
    events = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    return [
        {
            "op": e.key,
            "ms_per_step": round(e.self_cpu_time_total / 1000 / steps, 2),
            "share": round(e.self_cpu_time_total / total, 3),
            "calls_per_step": e.count // steps,
        }
        for e in events[:top]
    ]


class _CpuPerOp(TorchDispatchMode):
    """Process CPU seconds of every aten op called while active, by op name."""

    def __init__(self) -> None:
        super().__init__()
        self.seconds: dict[str, float] = defaultdict(float)

    def __torch_dispatch__(
        self, func: Any, types: Any, args: tuple[Any, ...] = (), kwargs: Any = None
    ) -> Any:
        c0 = time.process_time()
        out = func(*args, **(kwargs or {}))
        self.seconds[str(func.overloadpacket)] += time.process_time() - c0
        return out


def cpu_ops(fn: Callable[[], None], steps: int, top: int = 15) -> list[dict[str, Any]]:
    """The ``top`` aten ops by their own process CPU time over ``steps`` calls (ms per step)."""
    mode = _CpuPerOp()
    with mode:
        for _ in range(steps):
            fn()
    total = sum(mode.seconds.values()) or 1.0
    rows = sorted(mode.seconds.items(), key=lambda kv: -kv[1])[:top]
    return [
        {"op": op, "cpu_ms_per_step": round(s * 1000 / steps, 2), "share": round(s / total, 3)}
        for op, s in rows
    ]


def part_times(r: BenchRunner, batch: dict[str, Tensor], old: bool, runs: int) -> dict[str, float]:
    """Median CPU ms of each part of the network alone, forward + backward (layer_inputs)."""
    with reference_paths() if old else contextlib.nullcontext():
        parts = layer_inputs(r.net, batch)
        out = {}
        for name, (m, inputs) in parts.items():
            times = []
            for i in range(runs + 1):
                c0 = time.process_time()
                run_part(m, inputs)
                if i:
                    times.append((time.process_time() - c0) * 1000)
            out[name] = round(statistics.median(times), 2)
    r.opt.zero_grad(set_to_none=True)
    return out


def layer_inputs(net: nn.Module, batch: dict[str, Tensor]) -> dict[str, tuple[nn.Module, list]]:
    """Each timed part of ``net`` (its top-level children and every DeformConv2d and
    SPPBlock) with the inputs it received in one training forward on ``batch`` (detached
    copies; lists kept as lists)."""
    parts: dict[str, nn.Module] = dict(net.named_children())
    for name, m in net.named_modules():
        if isinstance(m, deform.DeformConv2d | blocks.SPPBlock):
            parts[name] = m
    seen: dict[str, tuple[nn.Module, list]] = {}

    def copy(a: Any) -> Any:
        if isinstance(a, list):
            return [copy(e) for e in a]
        return (a.detach().clone().requires_grad_(a.requires_grad), a.requires_grad)

    def hook(name: str) -> Any:
        def grab(m: nn.Module, args: tuple) -> None:
            seen.setdefault(name, (m, [copy(a) for a in args]))

        return grab

    handles = [m.register_forward_pre_hook(hook(n)) for n, m in parts.items()]
    try:
        net.train()(*(batch[k] for k in MAP_KEYS))
    finally:
        for h in handles:
            h.remove()
    return seen


def run_part(m: nn.Module, inputs: list) -> None:
    """Forward and backward of ``m`` alone on captured ``inputs`` (layer_inputs), the
    backward seeded with ones on every output map."""

    def fresh(a: Any) -> Any:
        if isinstance(a, list):
            return [fresh(e) for e in a]
        t, grad = a
        return t.detach().requires_grad_(grad)

    out = m(*(fresh(a) for a in inputs))
    flat = [out] if isinstance(out, Tensor) else list(_tensors(out))
    torch.stack([t.float().sum() for t in flat if t.requires_grad]).sum().backward()


def _tensors(obj: Any) -> Iterator[Tensor]:
    if isinstance(obj, Tensor):
        yield obj
    elif isinstance(obj, list | tuple):
        for e in obj:
            yield from _tensors(e)
    elif isinstance(obj, dict):
        for e in obj.values():
            yield from _tensors(e)
