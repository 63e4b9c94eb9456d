"""Model configuration: everything needed to rebuild a model, stored with every artifact."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..bands import all_ordered_pairs, get_sensor, validate_pairs
from ..errors import BadInput
from .backbones import BackboneSpec


@dataclass
class ModelConfig:
    arch: str
    preset: str
    sensor: str
    backbone: BackboneSpec
    input_size: tuple[int, int]
    ratio_pairs: list[tuple[int, int]]
    eps: float = 1e-3
    ratio_clamp: float | None = 50.0
    num_classes: int = 2
    class_names: list[str] = field(default_factory=lambda: ["soil", "oil"])
    head_hidden: int = 256
    head_dropout: float = 0.2
    diff_groups: str = "full"       # "full": Conv3x3 D->D as in Eq. (6); "depthwise": groups=D
    # normalisation (from the training split; identity until a model is trained)
    band_mean: list[float] | None = None
    band_std: list[float] | None = None
    ratio_mean: list[float] | None = None
    ratio_std: list[float] | None = None

    def __post_init__(self):
        sensor = get_sensor(self.sensor)
        if isinstance(self.backbone, dict):
            bb = dict(self.backbone)
            bb["layers"] = tuple(bb["layers"])
            self.backbone = BackboneSpec(**bb)
        self.input_size = tuple(int(v) for v in self.input_size)
        if len(self.input_size) != 2 or min(self.input_size) < 8:
            raise BadInput(f"input_size must be (H, W) with both >= 8, got {self.input_size}")
        if self.ratio_pairs == "all" or self.ratio_pairs is None:
            self.ratio_pairs = all_ordered_pairs(sensor.n_bands)
        self.ratio_pairs = validate_pairs(self.ratio_pairs, sensor.n_bands)
        if self.num_classes < 2:
            raise BadInput(f"num_classes must be >= 2, got {self.num_classes}")
        self.class_names = list(self.class_names)
        if len(self.class_names) != self.num_classes:
            raise BadInput(f"class_names has {len(self.class_names)} name(s) {self.class_names} but num_classes is "
                           f"{self.num_classes}; give one name per class")
        if self.diff_groups not in ("full", "depthwise"):
            raise BadInput(f"diff_groups must be 'full' or 'depthwise', got {self.diff_groups!r}")
        for name, n in (("band_mean", sensor.n_bands), ("band_std", sensor.n_bands),
                        ("ratio_mean", len(self.ratio_pairs)), ("ratio_std", len(self.ratio_pairs))):
            v = getattr(self, name)
            if v is not None and len(v) != n:
                raise BadInput(f"{name} has {len(v)} values, expected {n}")

    @property
    def n_bands(self) -> int:
        return get_sensor(self.sensor).n_bands

    @property
    def band_names(self) -> list[str]:
        return list(get_sensor(self.sensor).band_names)

    @property
    def input_shape(self) -> tuple[int, int, int, int]:
        return (1, self.n_bands, *self.input_size)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["backbone"] = self.backbone.to_dict()
        d["input_size"] = list(self.input_size)
        d["ratio_pairs"] = [list(p) for p in self.ratio_pairs]
        d["band_names"] = self.band_names
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names - {"band_names"}
        if unknown:
            raise BadInput(f"unknown model config fields: {', '.join(sorted(unknown))}")
        kw = {k: v for k, v in d.items() if k in names}
        kw["ratio_pairs"] = [tuple(p) for p in kw.get("ratio_pairs") or []] or "all"
        return cls(**kw)
