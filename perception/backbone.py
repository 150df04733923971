"""ResNet (He et al. 2016) and FPN (Lin et al. 2017), with torchvision's parameter names, so that
torchvision-format ImageNet weights a user has on disk load (``load_torchvision_weights``).

``ResNet.forward`` returns C2..C5 (strides 4, 8, 16, 32). With ``spatial_attention=True`` a spatial
attention module (the paper's SAM, eq. 10) multiplies the output of each of the four stages (layer1-4);
those modules are ``sam1..sam4``, outside torchvision's names. ``FPN`` returns P2..P6 (P6: P5 max-pooled
with stride 2, as SOLO does) with ``channel_attention=True`` putting a channel attention module (CAM,
eq. 8) at the end of each level.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812 (the PyTorch idiom)

from perception.attention import ChannelAttention, SpatialAttention


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, planes, H / stride, W / stride): two 3x3 convolutions plus the shortcut."""
        idt = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(out)) + idt)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, 4 planes, H / stride, W / stride): 1x1, 3x3, 1x1 convolutions plus the shortcut."""
        idt = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        return self.relu(self.bn3(self.conv3(out)) + idt)


DEPTHS = {18: (BasicBlock, (2, 2, 2, 2)), 34: (BasicBlock, (3, 4, 6, 3)), 50: (Bottleneck, (3, 4, 6, 3))}


class ResNet(nn.Module):
    def __init__(self, depth: int = 18, spatial_attention: bool = False, width: int = 64):
        """``width``: channels of the stem and of layer1 (torchvision: 64; layers 2-4 double it each);
        torchvision weights load only at 64."""
        super().__init__()
        if depth not in DEPTHS:
            raise ValueError(f"ResNet depth must be one of {sorted(DEPTHS)}")
        if width < 8 or width % 8:
            raise ValueError(f"ResNet width must be a multiple of 8 (torchvision: 64), not {width}")
        block, layers = DEPTHS[depth]
        self.inplanes = width
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        planes = tuple(width * m for m in (1, 2, 4, 8))
        self.layer1 = self._layer(block, planes[0], layers[0])
        self.layer2 = self._layer(block, planes[1], layers[1], 2)
        self.layer3 = self._layer(block, planes[2], layers[2], 2)
        self.layer4 = self._layer(block, planes[3], layers[3], 2)
        self.out_channels = tuple(c * block.expansion for c in planes)
        self.sams = nn.ModuleList([SpatialAttention() for _ in range(4)]) if spatial_attention else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def _layer(self, block, planes: int, n: int, stride: int = 1) -> nn.Sequential:
        down = None
        if stride != 1 or self.inplanes != planes * block.expansion:
            down = nn.Sequential(
                nn.Conv2d(self.inplanes, planes * block.expansion, 1, stride, bias=False),
                nn.BatchNorm2d(planes * block.expansion),
            )
        layers = [block(self.inplanes, planes, stride, down)]
        self.inplanes = planes * block.expansion
        layers += [block(self.inplanes, planes) for _ in range(1, n)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """(B, 3, H, W) image -> the four stages' features C2..C5 at strides 4, 8, 16, 32."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        outs = []
        for k, layer in enumerate((self.layer1, self.layer2, self.layer3, self.layer4)):
            x = layer(x)
            if self.sams is not None:
                x = x * self.sams[k](x)
            outs.append(x)
        return outs


def load_torchvision_weights(model: ResNet, path: Path) -> list[str]:
    """Load a torchvision ResNet state dict (e.g. ``resnet18-f37072fd.pth``) into ``model``; returns the
    model's keys it did not cover (the attention modules). Raises if a backbone key is missing."""
    state = torch.load(Path(path), map_location="cpu", weights_only=True)
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    result = model.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith("sams.")]
    if missing or result.unexpected_keys:
        raise ValueError(
            f"not a matching torchvision ResNet: missing {missing[:5]}, unexpected {result.unexpected_keys[:5]}"
        )
    return list(result.missing_keys)


class FPN(nn.Module):
    def __init__(self, in_channels: tuple[int, ...], out_channels: int = 256, channel_attention: bool = False):
        super().__init__()
        self.lateral = nn.ModuleList([nn.Conv2d(c, out_channels, 1) for c in in_channels])
        self.output = nn.ModuleList([nn.Conv2d(out_channels, out_channels, 3, padding=1) for _ in in_channels])
        self.cams = (
            nn.ModuleList([ChannelAttention(out_channels) for _ in range(len(in_channels) + 1)])
            if channel_attention
            else None
        )

    def forward(self, feats: list[torch.Tensor]) -> list[torch.Tensor]:
        """C2..C5 -> P2..P6 (strides 4..64), each with the FPN's channels."""
        lat = [conv(f) for conv, f in zip(self.lateral, feats, strict=True)]
        for k in range(len(lat) - 1, 0, -1):
            lat[k - 1] = lat[k - 1] + F.interpolate(lat[k], size=lat[k - 1].shape[-2:], mode="nearest")
        outs = [conv(x) for conv, x in zip(self.output, lat, strict=True)]
        outs.append(F.max_pool2d(outs[-1], 1, stride=2))
        if self.cams is not None:
            outs = [x * cam(x) for x, cam in zip(outs, self.cams, strict=True)]
        return outs
