"""PNG plots for training runs: loss curves and example panels (image | prediction | contacts)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _save(fig: Figure, path: str | Path, dpi: int) -> None:
    """Lay out, write ``fig`` as PNG at ``path`` (``dpi`` dots per inch) and free it."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_curves(history: list[dict[str, Any]], path: str | Path) -> None:
    """Training loss parts and validation held-out MAE (µm) per evaluation step -> PNG."""
    if not history:
        return
    epochs = [h.get("step", h["epoch"]) for h in history]  # x: optimizer steps
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 3.6))
    for key in ("loss", "heldout_l1", "input_l1"):
        ax0.plot(epochs, [h["train"][key] for h in history], label=key)
    ax0.set_xlabel("step")
    ax0.set_ylabel("train (µm)")
    ax0.legend()
    counts = sorted(history[-1].get("val", {}), key=int)
    for c in counts:
        ax1.plot(epochs, [h["val"][c] for h in history], label=f"net @ {c}")
        ax1.plot(epochs, [h["val_delaunay"][c] for h in history], "--", label=f"delaunay @ {c}")
    ax1.set_xlabel("step")
    ax1.set_ylabel("validation held-out MAE (µm)")
    ax1.legend(fontsize=8)
    _save(fig, path, dpi=80)


def plot_examples(
    examples: list[tuple[np.ndarray, np.ndarray, np.ndarray, str]], path: str | Path
) -> None:
    """Rows of image | prediction (µm) | contacts over the image -> PNG at ``path``.

    Each example: (image (H, W) float, prediction (H, W) µm, contacts (N, 3) x, y, µm, title).
    """
    if not examples:
        return
    fig, axes = plt.subplots(len(examples), 3, figsize=(11, 3.0 * len(examples)), squeeze=False)
    for row, (image, pred, points, title) in zip(axes, examples, strict=True):
        row[0].imshow(image, cmap="gray")
        row[0].set_title(title, fontsize=9)
        vmax = max(float(np.percentile(pred, 99.5)), 1e-3)
        im = row[1].imshow(pred, cmap="viridis", vmin=0.0, vmax=vmax)
        row[1].set_title("prediction (µm)", fontsize=9)
        fig.colorbar(im, ax=row[1], fraction=0.035)
        row[2].imshow(image, cmap="gray")
        row[2].scatter(
            points[:, 0], points[:, 1], c=points[:, 2], s=6, cmap="viridis", vmin=0.0, vmax=vmax
        )
        row[2].set_title(f"{len(points)} input contacts", fontsize=9)
        for ax in row:
            ax.set_axis_off()
    _save(fig, path, dpi=70)


def plot_comparison(examples: list[dict[str, Any]], methods: list[str], path: str | Path) -> None:
    """Fig. 5–7 style: per example, a row of image | truth | methods and a row of |error| maps.

    Each example: {"name", "image" (H, W[, C]), "gt" (H, W) µm, "points" (N, 3), "preds":
    {method: (H, W) µm}}. Written small (PNG well under 1 MB).
    """
    if not examples:
        return
    methods = [m for m in methods if m in examples[0]["preds"]]
    ncol = 2 + len(methods)
    fig, axes = plt.subplots(
        2 * len(examples), ncol, figsize=(2.2 * ncol, 3.4 * len(examples)), squeeze=False
    )
    for e, ex in enumerate(examples):
        top, bottom = axes[2 * e], axes[2 * e + 1]
        gt = ex["gt"]
        vmax = max(float(np.percentile(gt, 99.5)), 1e-3)
        img = np.asarray(ex["image"], dtype=np.float32)
        lo, hi = np.percentile(img, [1, 99])  # contrast stretch: bright-field contrast is weak
        top[0].imshow(img, cmap="gray", vmin=lo, vmax=hi)
        top[0].set_title(f"{ex['name']}\n{len(ex['points'])} contacts", fontsize=7)
        bottom[0].imshow(img, cmap="gray", vmin=lo, vmax=hi)
        bottom[0].scatter(ex["points"][:, 0], ex["points"][:, 1], s=1.5, c="r")
        top[1].imshow(gt, cmap="viridis", vmin=0, vmax=vmax)
        top[1].set_title("ground truth (µm)", fontsize=7)
        bottom[1].set_title("|error| (0–2 µm)", fontsize=7)
        bottom[1].imshow(np.zeros_like(gt), cmap="magma", vmin=0, vmax=2)
        for j, m in enumerate(methods, start=2):
            pred = ex["preds"][m]
            err = np.abs(pred - gt)
            top[j].imshow(pred, cmap="viridis", vmin=0, vmax=vmax)
            top[j].set_title(m, fontsize=7)
            bottom[j].imshow(err, cmap="magma", vmin=0, vmax=2.0)
            bottom[j].set_title(f"MAE {err.mean():.3f} µm", fontsize=7)
    for ax in axes.ravel():
        ax.set_axis_off()
    _save(fig, path, dpi=60)


def reliability_curves(datasets: dict[str, Any]) -> list[tuple[str, list[float], list[float]]]:
    """(label, nominal levels, observed coverage) per dataset, method with σ and kind (pixels,
    held-out), at each dataset's largest count; from evaluation report rows."""
    curves = []
    for name, ds in datasets.items():
        rows = [r for r in ds["rows"] if r.get("sigma_mean") is not None]
        if not rows:
            continue
        top = max(r["count"] for r in rows)
        for r in (r for r in rows if r["count"] == top):
            for kind in ("pixels", "heldout"):
                pts = sorted(
                    (float(k.rsplit("_", 1)[1]), v)
                    for k, v in r.items()
                    if k.startswith(f"coverage_{kind}_") and v is not None
                )
                if pts:
                    label = f"{name} {r['method']} {kind} @ {top}"
                    curves.append((label, [p for p, _ in pts], [v for _, v in pts]))
    return curves


def plot_reliability(datasets: dict[str, Any], path: str | Path) -> bool:
    """Reliability diagram (observed vs nominal interval coverage) -> PNG at ``path``;
    False (nothing written) when no method carried an uncertainty."""
    curves = reliability_curves(datasets)
    if not curves:
        return False
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
    for label, nominal, observed in curves:
        style = "-o" if "pixels" in label else "--s"
        ax.plot(nominal, observed, style, ms=3, lw=1.2, label=label)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("nominal coverage p of the central interval")
    ax.set_ylabel("observed coverage")
    ax.legend(fontsize=6)
    _save(fig, path, dpi=80)
    return True
