"""ResNet-18 image encoders, re-implemented with torchvision's module names.

PyPI's torchvision does not import beside the CPU torch wheel used here, so the
network is written out again; the names (``conv1, bn1, relu, maxpool,
layer1..layer4`` of ``BasicBlock`` with ``conv1/bn1/conv2/bn2/downsample.0/.1``,
``avgpool``) and the initialisation are torchvision's, so a torchvision
ResNet-18 state dict (without ``fc``) loads with a strict ``load_state_dict``.

Two knobs beyond torchvision: ``in_channels`` (4 for goal image + mask, 1 for
depth, ...) and ``width_mult``, which scales every stage's width (64, 128, 256,
512 at 1.0; 16, 32, 64, 128 at 0.25) for the small CPU presets.

Symbols: N images, C input channels, H x W image size, F = 512 * width_mult
output features.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from pixnav_models.errors import ConfigError

#: torchvision ResNet-18 stage widths at width_mult 1.0
STAGE_WIDTHS = (64, 128, 256, 512)


def stage_widths(width_mult: float) -> tuple[int, int, int, int]:
    """The four stage widths for ``width_mult`` (each at least 1 channel)."""
    if not (isinstance(width_mult, (int, float)) and 0 < width_mult <= 4):
        raise ConfigError("width_mult", f"must be a number in (0, 4], got {width_mult!r}")
    return tuple(max(1, int(round(w * width_mult))) for w in STAGE_WIDTHS)


def feature_dim(width_mult: float) -> int:
    """F, the pooled feature width of a ResNet-18 with ``width_mult``."""
    return stage_widths(width_mult)[-1]


class BasicBlock(nn.Module):
    """torchvision's ResNet BasicBlock: two 3x3 convs with batch norm and a residual."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(nn.Conv2d(inplanes, planes, 1, stride=stride, bias=False),
                                            nn.BatchNorm2d(planes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, C_in, h, w) -> (N, C_out, h / stride, w / stride)."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """ResNet-18 without its classifier: (N, C, H, W) -> (N, F) pooled features.

    Children in torchvision's order (conv1, bn1, relu, maxpool, layer1..layer4,
    avgpool), so ``nn.Sequential(*ResNet18().children(), nn.Flatten())`` is the
    original PixNav's ``history_backbone`` layout (keys ``0.weight``, ``1.*``,
    ``4.*`` .. ``7.*``).
    """

    def __init__(self, in_channels: int = 3, width_mult: float = 1.0):
        super().__init__()
        if isinstance(in_channels, bool) or not isinstance(in_channels, int) or in_channels < 1:
            raise ConfigError("in_channels", f"must be a positive integer, got {in_channels!r}")
        w1, w2, w3, w4 = stage_widths(width_mult)
        self.in_channels = in_channels
        self.out_features = w4
        self.conv1 = nn.Conv2d(in_channels, w1, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(w1)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = nn.Sequential(BasicBlock(w1, w1), BasicBlock(w1, w1))
        self.layer2 = nn.Sequential(BasicBlock(w1, w2, 2), BasicBlock(w2, w2))
        self.layer3 = nn.Sequential(BasicBlock(w2, w3, 2), BasicBlock(w3, w3))
        self.layer4 = nn.Sequential(BasicBlock(w3, w4, 2), BasicBlock(w4, w4))
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, C, H, W) -> (N, F)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)  # (N, F)


def sequential_backbone(in_channels: int = 3, width_mult: float = 1.0) -> nn.Sequential:
    """The original PixNav's backbone layout: ResNet-18's children without ``fc``, then Flatten.

    (N, C, H, W) -> (N, F); state-dict keys ``0.weight`` (conv1), ``1.*`` (bn1),
    ``4.*`` .. ``7.*`` (layer1..layer4).
    """
    return nn.Sequential(*ResNet18(in_channels, width_mult).children(), nn.Flatten())
