"""celldepth: dense cell height maps (µm) from a microscope image and sparse pipette contacts.

The SDK is ``from celldepth import DepthClient`` (celldepth.client); the server is
``celldepth.serve`` (``celldepth serve``), training ``celldepth.training`` (``celldepth-train``).
The SDK is imported on first use, so that ``import celldepth.core`` loads no network client.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from celldepth.client import DepthClient

__all__ = ["DepthClient"]


def __getattr__(name: str) -> object:
    if name == "DepthClient":
        from celldepth.client import DepthClient

        return DepthClient
    raise AttributeError(f"module 'celldepth' has no attribute {name!r}")
