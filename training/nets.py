"""Segmentation networks in plain torch (torchvision does not import beside the
local torch build).

- ``SepUNet``: the shipped network. A small U-Net built from depthwise-separable
  convolutions, with an LR-ASPP-like gated context at 1/16 and skips at 1/8, 1/4
  and 1/2. Output: logits for the four classes at 1/2 of the input size (the
  runtime resizes them straight to the crop's full resolution, one interpolation).
- ``DeepLabV3PlusR18``: the source paper's architecture (DeepLab v3+ on a
  ResNet-18, output stride 16, ASPP rates 6/12/18), kept for the comparison in
  the model card. Output: logits at 1/4 of the input size.

Classes: 0 background, 1 carcass, 2 ribs, 3 spine (ribs and spine are parts of
the carcass, so body = class != 0).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

NUM_CLASSES = 4
CLASS_NAMES = ("background", "carcass", "ribs", "spine")


def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, groups: int = 1, dilation: int = 1, act: bool = True) -> nn.Sequential:
    pad = dilation * (k // 2)
    layers: list[nn.Module] = [
        nn.Conv2d(cin, cout, k, stride, pad, dilation=dilation, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
    ]
    if act:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class SepConv(nn.Module):
    """Depthwise 3x3 then pointwise 1x1; residual when the shape is kept."""

    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.dw = conv_bn(cin, cin, 3, stride, groups=cin, dilation=dilation)
        self.pw = conv_bn(cin, cout, 1, act=False)
        self.residual = stride == 1 and cin == cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.pw(self.dw(x))
        if self.residual:
            y = y + x
        return F.relu(y)


class GatedContext(nn.Module):
    """LR-ASPP-like head: a 1x1 branch gated by global average pooling, so the
    deepest features know the whole carcass (which end is the neck)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.branch = conv_bn(cin, cout, 1)
        self.gate = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(cin, cout, 1), nn.Sigmoid())
        self.local = SepConv(cin, cout, dilation=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.branch(x) * self.gate(x) + self.local(x)


class SepUNet(nn.Module):
    def __init__(self, widths: tuple[int, int, int, int] = (16, 32, 96, 160), num_classes: int = NUM_CLASSES):
        super().__init__()
        w1, w2, w3, w4 = widths
        self.stem = nn.Sequential(conv_bn(3, w1, 3, 2), SepConv(w1, w1))  # 1/2
        self.enc2 = nn.Sequential(SepConv(w1, w2, 2), SepConv(w2, w2))  # 1/4
        self.enc3 = nn.Sequential(SepConv(w2, w3, 2), SepConv(w3, w3), SepConv(w3, w3))  # 1/8
        self.enc4 = nn.Sequential(SepConv(w3, w4, 2), SepConv(w4, w4, dilation=2), SepConv(w4, w4, dilation=4))  # 1/16
        self.context = GatedContext(w4, w3)
        self.dec3 = SepConv(w3 + w3, w3)
        self.dec2 = SepConv(w3 + w2, w2)
        self.dec1 = SepConv(w2 + w1, w2)
        self.head = nn.Sequential(SepConv(w2, w2), nn.Conv2d(w2, num_classes, 1))

    # Exported graphs (training.export) upsample by a constant factor of two, which is the same
    # interpolation when the input's sides are multiples of 16 (the export's contract) and lets
    # onnxruntime keep the decoder in its blocked layout (a 512x288 pass 10.4 -> 7.9 ms on 2 cores);
    # training takes other sizes (384x216) and upsamples to the skip's size.
    upsample_by_two = False

    def _up_cat(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        if self.upsample_by_two:
            x = F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)
        else:
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return torch.cat([x, skip], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s1 = self.stem(x)
        s2 = self.enc2(s1)
        s3 = self.enc3(s2)
        s4 = self.context(self.enc4(s3))
        d3 = self.dec3(self._up_cat(s4, s3))
        d2 = self.dec2(self._up_cat(d3, s2))
        d1 = self.dec1(self._up_cat(d2, s1))
        return self.head(d1)


# --- the paper's network, for the comparison -------------------------------------------------


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.c1 = conv_bn(cin, cout, 3, stride, dilation=dilation)
        self.c2 = conv_bn(cout, cout, 3, 1, dilation=dilation, act=False)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = conv_bn(cin, cout, 1, stride, act=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        idt = x if self.down is None else self.down(x)
        return F.relu(self.c2(self.c1(x)) + idt)


class ASPP(nn.Module):
    def __init__(self, cin: int, cout: int = 256, rates: tuple[int, ...] = (6, 12, 18)):
        super().__init__()
        self.branches = nn.ModuleList([conv_bn(cin, cout, 1)] + [conv_bn(cin, cout, 3, dilation=r) for r in rates])
        self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(cin, cout, 1, bias=False), nn.ReLU(inplace=True))
        self.project = conv_bn(cout * (len(rates) + 2), cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        outs = [b(x) for b in self.branches]
        outs.append(F.interpolate(self.pool(x), size=x.shape[-2:], mode="bilinear", align_corners=False))
        return self.project(torch.cat(outs, dim=1))


class DeepLabV3PlusR18(nn.Module):
    def __init__(self, num_classes: int = NUM_CLASSES):
        super().__init__()
        self.stem = nn.Sequential(conv_bn(3, 64, 7, 2), nn.MaxPool2d(3, 2, 1))  # 1/4
        self.layer1 = nn.Sequential(BasicBlock(64, 64), BasicBlock(64, 64))
        self.layer2 = nn.Sequential(BasicBlock(64, 128, 2), BasicBlock(128, 128))  # 1/8
        self.layer3 = nn.Sequential(BasicBlock(128, 256, 2), BasicBlock(256, 256))  # 1/16
        self.layer4 = nn.Sequential(BasicBlock(256, 512, 1, 2), BasicBlock(512, 512, 1, 2))  # 1/16, dilated
        self.aspp = ASPP(512)
        self.low = conv_bn(64, 48, 1)
        self.decoder = nn.Sequential(conv_bn(256 + 48, 256, 3), conv_bn(256, 256, 3), nn.Conv2d(256, num_classes, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        low = self.layer1(self.stem(x))
        y = self.aspp(self.layer4(self.layer3(self.layer2(low))))
        y = F.interpolate(y, size=low.shape[-2:], mode="bilinear", align_corners=False)
        return self.decoder(torch.cat([y, self.low(low)], dim=1))


NETWORKS = {"sepunet": SepUNet, "deeplabv3plus_r18": DeepLabV3PlusR18}


def build(name: str) -> nn.Module:
    try:
        return NETWORKS[name]()
    except KeyError:
        raise ValueError(f"unknown network {name!r}; known: {', '.join(NETWORKS)}") from None


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
