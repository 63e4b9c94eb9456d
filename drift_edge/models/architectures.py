"""The four architectures of the paper. All take raw bands ``[N, B, H, W]`` and return
logits ``[N, C]``; ratios and normalisation are computed inside the graph."""
from __future__ import annotations

import torch
from torch import nn

from ..bands import BandRatios
from ..errors import BadInput
from .backbones import ResNetEncoder
from .config import ModelConfig
from .registry import register_model


def _is_exporting() -> bool:
    if torch.jit.is_tracing() or torch.jit.is_scripting():
        return True
    if torch.onnx.is_in_onnx_export():
        return True
    compiler = getattr(torch, "compiler", None)
    return bool(compiler is not None and compiler.is_compiling())


class _Normalize(nn.Module):
    def __init__(self, n: int, mean, std):
        super().__init__()
        mean = torch.zeros(n) if mean is None else torch.tensor(mean, dtype=torch.float32)
        std = torch.ones(n) if std is None else torch.tensor(std, dtype=torch.float32)
        if torch.any(std <= 0):
            raise BadInput("normalisation std must be > 0")
        self.register_buffer("mean", mean.view(1, n, 1, 1))
        self.register_buffer("inv_std", (1.0 / std).view(1, n, 1, 1))

    def forward(self, x):
        return (x - self.mean) * self.inv_std


def mlp_head(in_dim: int, cfg: ModelConfig) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, cfg.head_hidden), nn.ReLU(inplace=True),
                         nn.Dropout(cfg.head_dropout), nn.Linear(cfg.head_hidden, cfg.num_classes))


class DriftBase(nn.Module):
    """Shared input handling: validation, raw normalisation, in-graph ratios."""

    uses_raw = True
    uses_ratio = True

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.config = cfg
        if self.uses_raw:
            self.norm_raw = _Normalize(cfg.n_bands, cfg.band_mean, cfg.band_std)
        if self.uses_ratio:
            self.ratios = BandRatios(cfg.ratio_pairs, cfg.eps, cfg.ratio_clamp)
            self.norm_ratio = _Normalize(len(cfg.ratio_pairs), cfg.ratio_mean, cfg.ratio_std)

    def check_input(self, x: torch.Tensor) -> None:
        if _is_exporting():
            return
        b = self.config.n_bands
        if x.dim() != 4 or x.shape[1] != b:
            raise BadInput(
                f"{self.config.arch}: expected input [N, {b}, H, W] "
                f"({', '.join(self.config.band_names)}), got {list(x.shape)}")

    def raw_input(self, x):
        return self.norm_raw(x)

    def ratio_input(self, x):
        return self.norm_ratio(self.ratios(x))

    def set_normalization(self, band_mean, band_std, ratio_mean=None, ratio_std=None) -> None:
        """Install training-split statistics (also recorded in ``config``)."""
        cfg = self.config
        if self.uses_raw:
            self.norm_raw.mean.copy_(torch.as_tensor(band_mean, dtype=torch.float32).view_as(self.norm_raw.mean))
            self.norm_raw.inv_std.copy_(1.0 / torch.as_tensor(band_std, dtype=torch.float32).view_as(self.norm_raw.inv_std))
        if self.uses_ratio and ratio_mean is not None:
            self.norm_ratio.mean.copy_(torch.as_tensor(ratio_mean, dtype=torch.float32).view_as(self.norm_ratio.mean))
            self.norm_ratio.inv_std.copy_(1.0 / torch.as_tensor(ratio_std, dtype=torch.float32).view_as(self.norm_ratio.inv_std))
        cfg.band_mean, cfg.band_std = [float(v) for v in band_mean], [float(v) for v in band_std]
        if ratio_mean is not None:
            cfg.ratio_mean, cfg.ratio_std = [float(v) for v in ratio_mean], [float(v) for v in ratio_std]


@register_model("raw-only")
class RawOnly(DriftBase):
    """One encoder on the raw bands X."""
    uses_ratio = False

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.enc_x = ResNetEncoder(cfg.n_bands, cfg.backbone)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.head = mlp_head(self.enc_x.out_channels, cfg)

    def forward(self, x):
        self.check_input(x)
        return self.head(torch.flatten(self.pool(self.enc_x(self.raw_input(x))), 1))


@register_model("ratio-only")
class RatioOnly(DriftBase):
    """One encoder on the ratio tensor R."""
    uses_raw = False

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.enc_r = ResNetEncoder(len(cfg.ratio_pairs), cfg.backbone)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.head = mlp_head(self.enc_r.out_channels, cfg)

    def forward(self, x):
        self.check_input(x)
        return self.head(torch.flatten(self.pool(self.enc_r(self.ratio_input(x))), 1))


@register_model("concat-fusion")
class ConcatFusion(DriftBase):
    """Two encoders (no shared weights); pooled features concatenated, no differential branch."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.enc_x = ResNetEncoder(cfg.n_bands, cfg.backbone)
        self.enc_r = ResNetEncoder(len(cfg.ratio_pairs), cfg.backbone)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.head = mlp_head(2 * self.enc_x.out_channels, cfg)

    def forward(self, x):
        self.check_input(x)
        fx = torch.flatten(self.pool(self.enc_x(self.raw_input(x))), 1)
        fr = torch.flatten(self.pool(self.enc_r(self.ratio_input(x))), 1)
        return self.head(torch.cat([fx, fr], dim=1))


class DifferentialBranch(nn.Module):
    """Eq. (6): F_delta = ReLU(BN(Conv3x3(|F_X - F_R|)))."""

    def __init__(self, channels: int, groups: str = "full"):
        super().__init__()
        g = channels if groups == "depthwise" else 1
        self.conv = nn.Conv2d(channels, channels, 3, 1, 1, groups=g, bias=False)
        self.bn = nn.BatchNorm2d(channels)
        self.act = nn.ReLU(inplace=True)

    def forward(self, fx, fr):
        return self.act(self.bn(self.conv(torch.abs(fx - fr))))


@register_model("drift")
class Drift(DriftBase):
    """DRIFT: two encoders, differential branch, z = [GAP(F_X), GAP(F_R), GAP(F_delta)], MLP.

    ``forward(x, return_diff=True)`` also returns ``GAP(F_delta)`` for the contrastive
    loss; the default call (the one that is traced and exported) returns logits only.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.enc_x = ResNetEncoder(cfg.n_bands, cfg.backbone)
        self.enc_r = ResNetEncoder(len(cfg.ratio_pairs), cfg.backbone)
        d = self.enc_x.out_channels
        self.diff = DifferentialBranch(d, cfg.diff_groups)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.head = mlp_head(3 * d, cfg)

    def forward(self, x, return_diff: bool = False):
        self.check_input(x)
        fx = self.enc_x(self.raw_input(x))
        fr = self.enc_r(self.ratio_input(x))
        fd = self.diff(fx, fr)
        zd = torch.flatten(self.pool(fd), 1)
        z = torch.cat([torch.flatten(self.pool(fx), 1), torch.flatten(self.pool(fr), 1), zd], dim=1)
        logits = self.head(z)
        if return_diff:
            return logits, zd
        return logits
