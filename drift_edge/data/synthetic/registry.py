"""The scene registry: which scene a sensor's data comes from, its class names and the function
that makes it; :func:`generate` makes one by sensor name."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ...errors import BadInput
from .difficulty import Difficulty, difficulty_record, resolve_difficulty
from .oil_on_soil import oil_on_soil
from .water_on_grass import water_on_grass


@dataclass(frozen=True)
class Scene:
    """One synthetic scene: the sensor it is made for, its name, its classes (label order) and
    ``make(n_samples, size, seed, difficulty, session_offset=0) -> (X, y, sequences, extras)``."""
    sensor: str
    name: str
    class_names: tuple[str, ...]
    make: Callable


#: every scene, by sensor name; a new scene is a module with its ``make`` and one entry here
SCENES = {s.sensor: s for s in (Scene("rededge-p", "oil-on-soil", ("soil", "oil"), oil_on_soil),
                                Scene("nir-10", "water-on-grass", ("dry", "wet"), water_on_grass))}
SCENARIOS = {s.sensor: s.name for s in SCENES.values()}
CLASS_NAMES = {s.name: list(s.class_names) for s in SCENES.values()}


def _scenario(sensor: str):
    scene = SCENES.get(sensor)
    if scene is None:
        raise BadInput(f"no synthetic scenario for sensor {sensor!r}; have {', '.join(SCENES)}")
    return scene.name, scene.make


def generate(sensor: str, n_samples: int, size=(32, 32), seed: int = 42, difficulty: Difficulty | str | None = None):
    """The scenario matching ``sensor``: ``(X, y, sequences, class_names, extras)``.
    ``difficulty``: a name (``"hard"``, the default, or ``"easy"``), a dict of knobs or a
    :class:`Difficulty`; ``extras["difficulty"]`` records it (:func:`difficulty_record`)."""
    if n_samples < 1:
        raise BadInput(f"n_samples must be >= 1, got {n_samples}")
    scenario, fn = _scenario(sensor)
    diff = resolve_difficulty(difficulty)
    x, y, seqs, extras = fn(n_samples, tuple(size), seed, diff)
    extras["scenario"] = scenario
    extras["difficulty"] = difficulty_record(diff)
    return x, y, seqs, list(CLASS_NAMES[scenario]), extras
