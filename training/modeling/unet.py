"""Plain four-level image-guided U-Net: the comparison baseline for the paper's network.

Same inputs and output contract as training/modeling/model.py (``forward(image, sparse, weight,
fill)`` with each (B, 1, H, W) float32, H and W multiples of 32, returning
``{"depth", "init", "aux"}``), so the same training loop, losses, export and
evaluation apply. Like the main network it predicts a residual on the global fill,
so that an untrained net degrades to Delaunay rather than to nonsense.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class UNetConfig:
    """width: channels of the first level (levels have width × 1, 2, 4, 8)."""

    width: int = 16
    use_local: bool = True
    use_global: bool = True


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    """Four resolution levels (1, 1/2, 1/4, 1/8) and a 1/16 bottleneck, skip connections."""

    def __init__(self, cfg: UNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        chans = [w, 2 * w, 4 * w, 8 * w]
        self.enc = nn.ModuleList()
        cin = 4
        for c in chans:
            self.enc.append(_block(cin, c))
            cin = c
        self.bottom = _block(chans[-1], chans[-1])
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for c in reversed(chans):
            self.up.append(nn.ConvTranspose2d(cin, c, 2, stride=2))
            self.dec.append(_block(2 * c, c))
            cin = c
        self.head = nn.Conv2d(w, 1, 1)
        self.aux_head = nn.Conv2d(chans[1], 1, 1)
        nn.init.zeros_(self.head.weight)
        assert self.head.bias is not None
        nn.init.zeros_(self.head.bias)

    def forward(
        self, image: torch.Tensor, sparse: torch.Tensor, weight: torch.Tensor, fill: torch.Tensor
    ) -> dict[str, torch.Tensor | list[torch.Tensor]]:
        """Inputs (B, 1, H, W) float32 -> {"depth": µm ≥ 0, "init": same, "aux": [1/2-res head]}."""
        if not self.cfg.use_local:
            sparse, weight = torch.zeros_like(sparse), torch.zeros_like(weight)
        if not self.cfg.use_global:
            fill = torch.zeros_like(fill)
        x = torch.cat([image, sparse, weight, fill], dim=1)
        skips = []
        for i, enc in enumerate(self.enc):
            x = enc(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        x = self.bottom(F.max_pool2d(x, 2))
        aux_feat = x
        for i, (up, dec) in enumerate(zip(self.up, self.dec, strict=True)):
            x = dec(torch.cat([up(x), skips[-1 - i]], dim=1))
            if i == 2:
                aux_feat = x
        depth = F.relu(fill + self.head(x))
        aux_res = F.interpolate(
            self.aux_head(aux_feat), size=fill.shape[-2:], mode="bilinear", align_corners=False
        )
        aux = F.relu(fill + aux_res)
        return {"depth": depth, "init": depth, "aux": [aux]}


def build_unet(cfg: UNetConfig) -> UNet:
    """The baseline U-Net for ``cfg``."""
    return UNet(cfg)
