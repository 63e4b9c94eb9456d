"""How hard the scenes are: the knobs of every nuisance (:class:`Difficulty`), the named
difficulties (``easy``, ``hard``) and the generator version recorded in dataset specs."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from ...errors import BadInput

GENERATOR_VERSION = 2          # recorded in dataset specs; bump when the scenes change


@dataclass(frozen=True)
class Difficulty:
    """Knobs of the acquisition model and the scene. The defaults are the ``hard`` scenes;
    :data:`EASY` switches the scene-level nuisances off. Every knob at 0 is "off"."""
    # --- acquisition, common to all bands (cancel in ratios), as in the original generator
    gain_range: tuple[float, float] = (0.4, 2.4)   # log-uniform per-sequence illumination/gain level
    band_gain_jitter: float = 0.15                 # lognormal sigma of per-band gain (light colour, sensor)
    frame_gain_jitter: float = 0.08                # lognormal sigma of per-frame change within a sequence
    shadow_strength: float = 0.5                   # max darkening of smooth shading / cast shadows
    noise: float = 0.004                           # additive noise sigma (reflectance units)
    shot_noise: float = 0.01                       # signal-dependent noise: sigma = shot_noise * sqrt(signal)
    frames_per_sequence: int = 4                   # hard: more, shorter sequences (easy: 8)
    # --- spatially varying colour nuisances (do not cancel in ratios)
    moisture: float = 0.5          # max wetness (0..1) of wet patches / dry-wet transitions
    minerals: float = 0.4          # strength (log reflectance) of iron-oxide and organic-matter patches
    vegetation: float = 0.3       # max fractional cover of vegetation / litter patches
    shadow_tint: float = 0.25      # skylight colour in shadows: log darkening of the longest band relative to the shortest
    vignetting: float = 0.25       # max per-band radial falloff at the image corners
    misregistration_px: float = 1.0  # max band-to-band shift in pixels (sub-pixel, per sequence + per frame)
    glints: float = 1.5            # expected specular glints per image on fully wet (or oiled) ground
    # --- the target (oil patch, hot-water region)
    layout: str = "random"         # "central" (near the centre, fixed size schedule) | "random"
    sheen_fraction: float = 0.15   # share of sessions whose target is a thin sheen / faint wet region

    def __post_init__(self):
        if self.layout not in ("central", "random"):
            raise BadInput(f"difficulty layout must be 'central' or 'random', got {self.layout!r}")
        lo, hi = self.gain_range
        if not 0 < lo <= hi:
            raise BadInput(f"gain_range must satisfy 0 < lo <= hi, got {self.gain_range}")
        if self.frames_per_sequence < 1:
            raise BadInput(f"frames_per_sequence must be >= 1, got {self.frames_per_sequence}")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and v < 0:
                raise BadInput(f"difficulty knob {f.name} must be >= 0, got {v}")
        if self.moisture > 1 or self.vegetation > 1 or self.vignetting >= 1 or self.sheen_fraction > 1:
            raise BadInput("moisture, vegetation and sheen_fraction must be <= 1 and vignetting < 1")

    @property
    def scene_nuisances(self) -> bool:
        """Whether any of the ratio-changing nuisances or the random layout is on."""
        return bool(self.moisture or self.minerals or self.vegetation or self.shadow_tint or self.vignetting
                    or self.misregistration_px or self.glints or self.layout != "central")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["gain_range"] = list(self.gain_range)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Difficulty":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise BadInput(f"unknown difficulty knobs {sorted(unknown)}; known: {sorted(known)}")
        d = dict(d)
        if "gain_range" in d:
            d["gain_range"] = tuple(float(v) for v in d["gain_range"])
        return cls(**d)


HARD = Difficulty()
EASY = Difficulty(frames_per_sequence=8, moisture=0.0, minerals=0.0, vegetation=0.0, shadow_tint=0.0, vignetting=0.0,
                  misregistration_px=0.0, glints=0.0, layout="central", sheen_fraction=0.0)
DIFFICULTIES = {"easy": EASY, "hard": HARD}
DEFAULT_DIFFICULTY = "hard"


def resolve_difficulty(spec=None) -> Difficulty:
    """A :class:`Difficulty` from ``None`` (the default, ``hard``), a name in
    :data:`DIFFICULTIES`, a dict of knobs (as recorded by :func:`difficulty_record`) or a
    :class:`Difficulty`."""
    if spec is None:
        return DIFFICULTIES[DEFAULT_DIFFICULTY]
    if isinstance(spec, Difficulty):
        return spec
    if isinstance(spec, str):
        try:
            return DIFFICULTIES[spec]
        except KeyError:
            raise BadInput(f"unknown difficulty {spec!r}; valid: {', '.join(DIFFICULTIES)}") from None
    if isinstance(spec, dict):
        return Difficulty.from_dict(spec)
    raise BadInput(f"difficulty must be a name, a dict or a Difficulty, got {type(spec).__name__}")


def difficulty_record(diff: Difficulty):
    """What a dataset's info records: the preset name where the knobs equal one, else the knobs."""
    for name, d in DIFFICULTIES.items():
        if d == diff:
            return name
    return diff.to_dict()
