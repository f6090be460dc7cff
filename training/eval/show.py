"""`celldepth-train show DIR NAME -o fig.png`: image | true height | contacts overlay.

Works on real-rig datasets too: without ``depth/NAME.tif`` the middle panel is replaced
by the contacts coloured by height on an empty axis.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from celldepth.core.dataset import Dataset

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.cm import ScalarMappable
    from matplotlib.figure import Figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="dataset folder")
    parser.add_argument("name", help="sample name (image stem)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="figure (.png)")
    parser.add_argument("--vmax", type=float, default=None, help="colour scale top, µm")
    parser.add_argument("--dpi", type=int, default=110)


def _gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image, dtype=np.float64)
    return img.mean(axis=2) if img.ndim == 3 else img


def _height_panel(
    ax: Axes,
    fig: Figure,
    depth: np.ndarray | None,
    pts: np.ndarray,
    shape: tuple[int, int],
    top: float,
) -> None:
    """True height (colormap, µm) or, without depth/, the contacts coloured by height."""
    im: ScalarMappable
    if depth is not None:
        im = ax.imshow(depth, cmap="viridis", vmin=0.0, vmax=top)
        ax.set_title(f"true height (max {depth.max():.2f} µm)")
    else:
        ax.set_facecolor("0.9")
        ax.set_aspect("equal")
        im = ax.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], s=8, cmap="viridis", vmin=0.0, vmax=top)
        ax.set_xlim(-0.5, shape[1] - 0.5)
        ax.set_ylim(shape[0] - 0.5, -0.5)
        ax.set_title("no depth/: contacts only")
    fig.colorbar(im, ax=ax, label="height (µm)", shrink=0.9)


def _contacts_panel(
    ax: Axes, fig: Figure, image: np.ndarray, pts: np.ndarray, kinds: list[str], top: float
) -> None:
    """Contacts over the image: cells coloured by reading, substrate as red crosses."""
    ax.imshow(image, cmap="gray")
    cell = np.array([k != "substrate" for k in kinds], dtype=bool)
    sc = ax.scatter(
        pts[cell, 0],
        pts[cell, 1],
        c=pts[cell, 2],
        s=10,
        cmap="viridis",
        vmin=0.0,
        vmax=top,
        edgecolors="k",
        linewidths=0.3,
    )
    ax.scatter(pts[~cell, 0], pts[~cell, 1], s=10, marker="x", c="r", linewidths=0.8)
    ax.set_title(f"{len(pts)} contacts ({int((~cell).sum())} substrate ×)")
    fig.colorbar(sc, ax=ax, label="contact height (µm)", shrink=0.9)


def draw(ds: Dataset, name: str, output: Path, vmax: float | None = None, dpi: int = 110) -> None:
    """Write the three-panel figure for sample ``name`` of ``ds`` to ``output`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    image = _gray(ds.image(name))
    contacts = ds.contacts(name)
    depth = ds.depth(name)
    pts = contacts.points
    top = vmax or float(
        max(
            np.nanmax(depth) if depth is not None else 0.0,
            pts[:, 2].max() if len(pts) else 1.0,
            1.0,
        )
    )
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    axes[0].imshow(image, cmap="gray")
    axes[0].set_title(f"{name}: image ({ds.meta.modality}, {ds.meta.pixel_size_um} µm/px)")
    _height_panel(axes[1], fig, depth, pts, image.shape, top)
    _contacts_panel(axes[2], fig, image, pts, contacts.kinds, top)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=dpi)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    ds = Dataset(args.data)
    draw(ds, args.name, args.output, args.vmax, args.dpi)
    print(args.output)
    return 0
