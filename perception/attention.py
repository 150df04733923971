"""Attention modules of the paper's two improvements (CBAM split in two, Woo et al. 2018) and ASPP.

Shapes are (N, C, H, W). ``ChannelAttention`` returns the weights (N, C, 1, 1) of eq. (8):
M_c = sigmoid(MLP(GAP(F)) + MLP(GMP(F))), the MLP shared (C -> C/r -> C). ``SpatialAttention`` returns
(N, 1, H, W) of eq. (10): M_s = sigmoid(conv7x7([mean_c(F); max_c(F)])). Multiply them onto F.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812 (the PyTorch idiom)


class ChannelAttention(nn.Module):
    def __init__(self, channels: int, reduction: int = 16):
        super().__init__()
        hidden = max(channels // reduction, 4)
        self.mlp = nn.Sequential(
            nn.Conv2d(channels, hidden, 1, bias=False),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, channels, 1, bias=False),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W): ``x`` scaled by each channel's weight in (0, 1)."""
        avg = self.mlp(F.adaptive_avg_pool2d(x, 1))
        mx = self.mlp(F.adaptive_max_pool2d(x, 1))
        return torch.sigmoid(avg + mx)


class SpatialAttention(nn.Module):
    def __init__(self, kernel_size: int = 7):
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel_size, padding=kernel_size // 2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W): ``x`` scaled by each pixel's weight in (0, 1)."""
        pooled = torch.cat([x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)], dim=1)
        return torch.sigmoid(self.conv(pooled))


class ASPP(nn.Module):
    """Atrous spatial pyramid pooling (Chen et al. 2017): a 1x1 conv, one 3x3 atrous conv per rate and
    an image-level pooling branch, concatenated and fused by a 1x1 conv back to ``out_channels``."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        rates: tuple[int, ...] = (2, 4, 6),
        branch_channels: int | None = None,
    ):
        super().__init__()
        b = branch_channels or out_channels // 2

        def cbr(k: int, d: int = 1) -> nn.Sequential:
            return nn.Sequential(
                nn.Conv2d(in_channels, b, k, padding=0 if k == 1 else d, dilation=d, bias=False),
                nn.BatchNorm2d(b),
                nn.ReLU(inplace=True),
            )

        self.branches = nn.ModuleList([cbr(1), *[cbr(3, r) for r in rates]])
        self.pool = nn.Sequential(
            nn.AdaptiveAvgPool2d(1), nn.Conv2d(in_channels, b, 1, bias=False), nn.ReLU(inplace=True)
        )
        self.project = nn.Sequential(
            nn.Conv2d(b * (len(rates) + 2), out_channels, 1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, out channels, H, W): the dilated branches and the image pooling, fused."""
        h, w = x.shape[-2:]
        outs = [branch(x) for branch in self.branches]
        outs.append(F.interpolate(self.pool(x), size=(h, w), mode="nearest"))
        return self.project(torch.cat(outs, dim=1))
