"""Cultured neurons: small tall somas with thin neurites (``rig-facts.md``, other lines).

Somas are caps 8–15 µm across (elongation 1–1.4), 4–9 µm tall with profile
(1 − q²)^p, p 0.5–0.9, each with a large central nucleus (60–75 % of the soma radius)
and 1–2 nucleoli. Each soma sends 2–7 neurites as worm-like chains (dendrites 20–120 µm,
one axon 100–400 µm), each with 0–2 branches; a neurite is a tube of radius 0.5–1.2 µm
at the soma tapering to 0.2–0.3 µm, 0.3–0.8 µm high tapering to 0.15–0.3 µm (≈ 0.5 µm),
with varicosities (beads 1.3–1.8 × wider and higher every 5–15 µm) on axons and a growth
cone (a 0.1–0.3 µm flat disc of 2–5 µm radius) at each tip. With probability 0.4 the
neurons grow on a carpet of 1–4 flat glial cells (0.2–0.8 µm, radius 25–60 µm). Neurites
crossing each other pile up ("sum") or form an envelope ("max"), per scene; on glia
always "sum". Twice the ``mitotic_fraction`` of somas are rounded dead cells (radius 3–5 µm,
4–8 µm tall). ``confluence`` 1 ≈ one neuron per 1500 µm² (typical plating density).
"""

from __future__ import annotations

import numpy as np

from celldepth.training.sim.cell_layout import place_seeds
from celldepth.training.sim.families.base import (
    Canvas,
    Geometry,
    cap_patch,
    count_rounded,
    ellipse_q,
    window,
)
from celldepth.training.sim.families.layers import Layers
from celldepth.training.sim.families.shapes import centreline, tube_profile

AREA_PER_NEURON_UM2 = 1500.0
EXTEND_UM = 100.0  # somas this far outside the canvas still send neurites into it


def _neurite(
    start: np.ndarray, angle: float, length: float, axon: bool, px: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One neurite: centreline (N, 2) px, radius (N,) px, height (N,) µm."""
    line = centreline(tuple(start), angle, length / px, rng.normal(0, 0.003) * px, 0.03, rng)
    s = np.linspace(0.0, 1.0, len(line))
    r0, r1 = rng.uniform(0.5, 1.2), rng.uniform(0.2, 0.3)
    h0, h1 = rng.uniform(0.3, 0.8), rng.uniform(0.15, 0.3)
    radius = r0 + (r1 - r0) * np.sqrt(s)
    height = h0 + (h1 - h0) * np.sqrt(s)
    if axon:
        period = rng.uniform(5.0, 15.0) / length
        phase = rng.uniform(0, 2 * np.pi)
        bead = np.clip(np.cos(2 * np.pi * s / period + phase), 0.0, 1.0) ** 8
        grow = 1.0 + rng.uniform(0.3, 0.8) * bead
        radius, height = radius * grow, height * grow
    return line, radius / px, height


def _arbor(
    soma: np.ndarray, r_soma: float, px: float, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """All neurites (with branches) of one soma at ``soma`` px, radius ``r_soma`` µm."""
    out = []
    k = int(rng.integers(2, 8))
    angles = rng.uniform(0, 2 * np.pi) + np.sort(rng.uniform(0, 2 * np.pi, k))
    for j, ang in enumerate(angles):
        axon = j == 0
        length = rng.uniform(100.0, 400.0) if axon else rng.uniform(20.0, 120.0)
        start = soma + np.array([np.cos(ang), np.sin(ang)]) * r_soma / px
        trunk = _neurite(start, ang, length, axon, px, rng)
        out.append(trunk)
        for _ in range(int(rng.integers(0, 3))):
            at = int(rng.uniform(0.2, 0.8) * (len(trunk[0]) - 1))
            side = ang + rng.choice([-1, 1]) * rng.uniform(0.4, 1.2)
            b = _neurite(trunk[0][at], side, rng.uniform(10.0, 60.0), False, px, rng)
            out.append((b[0], b[1] * 0.8, b[2] * 0.8))
    return out


def _soma(
    canvas: Canvas, c: np.ndarray, rng: np.random.Generator
) -> (
    tuple[
        np.ndarray, tuple[slice, slice], np.ndarray, tuple[float, float, float, float, float], float
    ]
    | None
):
    """Soma cap: (height µm, window, nucleus q, nucleus (cx, cy, a, b, θ), radius µm)."""
    px = canvas.px
    r = rng.uniform(4.0, 7.5)
    e, th = rng.uniform(1.0, 1.4), rng.uniform(0, np.pi)
    win = window(canvas.shape, float(c[0]), float(c[1]), r * e / px + 2)
    if win is None:
        return None
    body = (float(c[0]), float(c[1]), r * np.sqrt(e), r / np.sqrt(e), th)
    h = cap_patch(win, body, px, rng.uniform(4.0, 9.0), rng.uniform(0.5, 0.9))
    rn = r * rng.uniform(0.6, 0.75)
    nuc = (float(c[0]), float(c[1]), rn * np.sqrt(e), rn / np.sqrt(e), th)
    return h, win, ellipse_q(win, *nuc, px), nuc, r


def _glia(canvas: Canvas, layers: Layers, first: int, rng: np.random.Generator) -> int:
    """1–4 flat glial cells as labels ``first``…; returns how many were drawn."""
    px, (h, w) = canvas.px, canvas.shape
    k = int(rng.integers(1, 5))
    for j in range(k):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(25.0, 60.0)
        win = window(canvas.shape, cx, cy, 1.5 * r / px)
        if win is None:
            continue
        q = ellipse_q(win, cx, cy, r * rng.uniform(1.0, 1.5), r, rng.uniform(0, np.pi), px)
        edge = np.clip((1.0 - q) * r / rng.uniform(2.0, 6.0), 0.0, 1.0)
        patch = (rng.uniform(0.2, 0.8) * edge).astype(np.float32)
        layers.add(first + j, patch, win, "max")
    return k


def _dead(
    layers: Layers, label: int, c: np.ndarray, mode: str, canvas: Canvas, rng: np.random.Generator
) -> None:
    """A rounded dead cell: a cap of radius 3–5 µm, 4–8 µm tall."""
    cx, cy = float(c[0]), float(c[1])
    win = window(canvas.shape, cx, cy, 5.0 / canvas.px + 2)
    if win is not None:
        r = rng.uniform(3.0, 5.0)
        cap = cap_patch(win, (cx, cy, r, r, 0.0), canvas.px, rng.uniform(4.0, 8.0))
        layers.add(label, cap, win, mode)


def _growth_cone(
    layers: Layers, label: int, tip: np.ndarray, canvas: Canvas, rng: np.random.Generator
) -> None:
    """A flat growth cone (0.1–0.3 µm, radius 2–5 µm) at a neurite's tip."""
    cx, cy = float(tip[0]), float(tip[1])
    r = rng.uniform(2.0, 5.0)
    win = window(canvas.shape, cx, cy, r / canvas.px + 1)
    if win is not None:
        cone = (cx, cy, r, r * 0.7, rng.uniform(0, np.pi))
        layers.add(label, cap_patch(win, cone, canvas.px, rng.uniform(0.1, 0.3), 0.3), win, "max")


def _neuron(
    layers: Layers, label: int, c: np.ndarray, mode: str, canvas: Canvas, rng: np.random.Generator
) -> None:
    """Soma (when on the canvas), neurites and growth cones of neuron ``label``."""
    soma = _soma(canvas, c, rng)
    r = 6.0
    if soma is not None:
        h, win, q, nuc, r = soma
        layers.add(label, h, win, mode, q, nuc)
    for line, radius, height in _arbor(c, r, canvas.px, rng):
        tube = tube_profile(canvas.shape, line, radius, value=height)
        if tube is not None:
            layers.add(label, tube[0], tube[1], mode)
        _growth_cone(layers, label, line[-1], canvas, rng)


def build(canvas: Canvas, rng: np.random.Generator) -> Geometry:
    """Neurons (somas, neurites, growth cones) on ``canvas`` (see the module docstring)."""
    px, (fh, fw), shape = canvas.px, canvas.frame, canvas.shape
    n_frame = canvas.confluence * rng.uniform(0.85, 1.15) * fh * fw * px * px / AREA_PER_NEURON_UM2
    ext = EXTEND_UM / px
    eh, ew = shape[0] + 2 * ext, shape[1] + 2 * ext
    n = max(1, round(n_frame * eh * ew / (fh * fw)))
    seeds = place_seeds(n, (0, 0, int(ew), int(eh)), 20.0 / px, np.ones((1, 1)), rng) - ext
    n = len(seeds)
    glia = rng.random() < 0.4
    layers = Layers(shape, n + 4, canvas.dn_cytoplasm, rng)
    mode = "sum" if glia or rng.random() < 0.5 else "max"  # neurons lie on the glia
    n_glia = _glia(canvas, layers, n + 1, rng) if glia else 0
    dead = rng.random(n) < 2 * canvas.mitotic_fraction
    for i, c in enumerate(seeds):
        (_dead if dead[i] else _neuron)(layers, i + 1, c, mode, canvas, rng)
    kinds = ["rounded" if d else "soma" for d in dead] + ["glia"] * 4
    centres = np.concatenate([seeds, np.full((4, 2), -1e6)])
    params = {"n_seeds": n, "n_mitotic": count_rounded(kinds), "layering": mode, "n_glia": n_glia}
    return layers.geometry(centres, kinds, px, rng, params, nucleoli_count=(1, 3))
