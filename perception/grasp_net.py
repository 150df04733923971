"""GR-ConvNet (Kumra et al. 2020) and the paper's improved version (sec. 3.2: ASPP + channel attention).

Input (N, C, H, W): RGB-D (C = 4: depth first, then RGB, as GR-ConvNet stacks them), RGB (3) or depth
(1); H and W multiples of 4. Output: four (N, 1, H, W) maps at input resolution: grasp quality,
cos 2theta, sin 2theta and width (the opening in pixels / ``WIDTH_SCALE``).

Layers (channel size c, 32 in the original): conv 9x9 c -> conv 4x4/2 2c -> conv 4x4/2 4c (each
conv-BN-ReLU), [improved: ASPP 4c -> 4c], five residual blocks at 4c [improved: channel attention on the
residual branch before the sum], transposed convs 4x4/2 -> 2c, 4x4/2 -> c, 9x9 -> c, four 2x2 heads.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812 (the PyTorch idiom)

from perception.attention import ASPP, ChannelAttention

WIDTH_SCALE = 150.0  # width map = opening in pixels / WIDTH_SCALE (as GR-ConvNet)


@dataclass(frozen=True)
class GraspNetConfig:
    improved: bool = True  # False: the original GR-ConvNet (the ablation)
    input_channels: int = 4
    channels: int = 32
    aspp_rates: tuple[int, ...] = (2, 4, 6)  # at 1/4 resolution
    dropout: float = 0.1


class ResidualBlock(nn.Module):
    def __init__(self, channels: int, attention: bool):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)
        self.cam = ChannelAttention(channels) if attention else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W): two 3x3 convolutions plus the input."""
        y = self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))
        if self.cam is not None:
            y = y * self.cam(y)
        return x + y


class GraspNet(nn.Module):
    def __init__(self, cfg: GraspNetConfig = GraspNetConfig()):
        super().__init__()
        self.cfg = cfg
        c = cfg.channels
        self.conv1 = nn.Conv2d(cfg.input_channels, c, 9, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, 2 * c, 4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(4 * c)
        self.aspp = ASPP(4 * c, 4 * c, cfg.aspp_rates) if cfg.improved else None
        self.res = nn.Sequential(*[ResidualBlock(4 * c, attention=cfg.improved) for _ in range(5)])
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, 9, padding=4)
        self.heads = nn.ModuleList([nn.Conv2d(c, 1, 2) for _ in range(4)])
        self.dropout = nn.Dropout(cfg.dropout) if cfg.dropout > 0 else nn.Identity()
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.xavier_uniform_(m.weight, gain=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, C, H, W) input -> the quality, cos 2θ, sin 2θ and width maps, each (B, 1, H, W)."""
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.bn3(self.conv3(x)))
        if self.aspp is not None:
            x = self.aspp(x)
        x = self.res(x)
        x = F.relu(self.bn4(self.conv4(x)))
        x = F.relu(self.bn5(self.conv5(x)))
        x = self.dropout(self.conv6(x))
        q, cos, sin, width = (head(x) for head in self.heads)
        return q, cos, sin, width


def grasp_loss(pred: tuple[torch.Tensor, ...], target: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
    """Smooth L1 on each map, summed (GR-ConvNet eq. 6-7). ``target``: (N, 4, H, W) q, cos, sin, width."""
    names = ("quality", "cos", "sin", "width")
    parts = {
        n: F.smooth_l1_loss(p.float(), target[:, k : k + 1]) for k, (n, p) in enumerate(zip(names, pred, strict=True))
    }
    total = sum(parts.values())
    return total, {k: float(v.detach()) for k, v in parts.items()}
