"""ResNet-style encoders: basic and bottleneck residual blocks, variants as data.

Every block computes the paper's Eq. (4), ``H_l = ReLU(H_{l-1} + f_l(H_{l-1}))``, where
``f_l`` is two 3x3 conv + BN (basic) or 1x1-3x3-1x1 conv + BN (bottleneck); a 1x1
projection replaces the identity when the shape changes.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from torch import nn

from ..errors import BadInput


@dataclass(frozen=True)
class BackboneSpec:
    block: str = "basic"            # "basic" | "bottleneck"
    layers: tuple[int, ...] = (2, 2, 2, 2)
    width: int = 64                 # channels of the stem and first stage
    stem: str = "imagenet"          # "imagenet" (7x7 s2 + maxpool) | "small" (3x3 s1)

    def __post_init__(self):
        if self.block not in BLOCKS:
            raise BadInput(f"unknown block {self.block!r}; valid: {', '.join(BLOCKS)}")
        if not self.layers or any(int(n) < 1 for n in self.layers):
            raise BadInput(f"layers must be positive block counts, got {self.layers}")
        if self.width < 1:
            raise BadInput(f"width must be >= 1, got {self.width}")
        if self.stem not in ("imagenet", "small"):
            raise BadInput(f"unknown stem {self.stem!r}; valid: imagenet, small")

    @property
    def out_channels(self) -> int:
        return self.width * 2 ** (len(self.layers) - 1) * BLOCKS[self.block].expansion

    def to_dict(self) -> dict:
        d = asdict(self)
        d["layers"] = list(self.layers)
        return d


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, in_ch: int, planes: int, stride: int = 1):
        super().__init__()
        out_ch = planes * self.expansion
        self.residual = nn.Sequential(
            nn.Conv2d(in_ch, planes, 3, stride, 1, bias=False), nn.BatchNorm2d(planes),
            nn.ReLU(inplace=True),
            nn.Conv2d(planes, out_ch, 3, 1, 1, bias=False), nn.BatchNorm2d(out_ch),
        )
        self.shortcut = _shortcut(in_ch, out_ch, stride)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x):
        return self.act(self.shortcut(x) + self.residual(x))


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, in_ch: int, planes: int, stride: int = 1):
        super().__init__()
        out_ch = planes * self.expansion
        self.residual = nn.Sequential(
            nn.Conv2d(in_ch, planes, 1, bias=False), nn.BatchNorm2d(planes), nn.ReLU(inplace=True),
            nn.Conv2d(planes, planes, 3, stride, 1, bias=False), nn.BatchNorm2d(planes),
            nn.ReLU(inplace=True),
            nn.Conv2d(planes, out_ch, 1, bias=False), nn.BatchNorm2d(out_ch),
        )
        self.shortcut = _shortcut(in_ch, out_ch, stride)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x):
        return self.act(self.shortcut(x) + self.residual(x))


BLOCKS = {"basic": BasicBlock, "bottleneck": Bottleneck}


def _shortcut(in_ch: int, out_ch: int, stride: int) -> nn.Module:
    if stride == 1 and in_ch == out_ch:
        return nn.Identity()
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm2d(out_ch))


class ResNetEncoder(nn.Module):
    """Feature extractor: returns the last feature map ``[N, D, H', W']`` (no pooling)."""

    def __init__(self, in_channels: int, spec: BackboneSpec):
        super().__init__()
        if in_channels < 1:
            raise BadInput(f"encoder needs at least one input channel, got {in_channels}")
        self.spec = spec
        block = BLOCKS[spec.block]
        w = spec.width
        if spec.stem == "imagenet":
            self.stem = nn.Sequential(
                nn.Conv2d(in_channels, w, 7, 2, 3, bias=False), nn.BatchNorm2d(w),
                nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1))
        else:
            self.stem = nn.Sequential(
                nn.Conv2d(in_channels, w, 3, 1, 1, bias=False), nn.BatchNorm2d(w),
                nn.ReLU(inplace=True))
        stages = []
        in_ch = w
        for i, n_blocks in enumerate(spec.layers):
            planes = w * 2 ** i
            blocks = []
            for j in range(int(n_blocks)):
                stride = 2 if (i > 0 and j == 0) else 1
                blocks.append(block(in_ch, planes, stride))
                in_ch = planes * block.expansion
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.Sequential(*stages)
        self.out_channels = in_ch
        _init_weights(self)

    def forward(self, x):
        return self.stages(self.stem(x))


def _init_weights(module: nn.Module) -> None:
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
    # zero-init the last BN of each residual branch: each block starts near identity
    for m in module.modules():
        if isinstance(m, (BasicBlock, Bottleneck)):
            nn.init.zeros_(m.residual[-1].weight)
