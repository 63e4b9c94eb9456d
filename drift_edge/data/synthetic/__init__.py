"""Synthetic scenes that follow the paper's acquisition model ``X = g * S + eta`` (Eq. 1).

``S`` is a band-wise reflectance scene, ``g`` a per-sample, per-band multiplicative factor
(illumination level and colour, sensor gain) times a smooth spatial shading field (shadows),
``eta`` additive sensor noise; the result is quantised to 16-bit DN and returned
reflectance-scaled (DN / 65535), exactly like a real capture after loading.

Two scenarios of the paper:

- ``oil-on-soil`` (sensor ``rededge-p``, classes ``soil``, ``oil``): textured soil; a session
  is three passes over clean soil then three oil-addition stages, each one *sequence* of
  consecutive frames (classes balanced). Oil grows in area and thickness stage by stage and
  darkens red, red edge and NIR much more than blue and green.
- ``water-on-grass`` (sensor ``nir-10``, classes ``dry``, ``wet``): grass with a NIR plateau
  and a reflectance peak near 897 nm under sunlight, LED or halogen light (different
  spectral shapes of ``g``); hot water lowers the NIR response in a region, increasingly at
  T1 < T2 < T3 (paper: "a decrease that becomes more evident over time"). Sequences: three
  dry "before" sequences and T1, T2, T3 of each (session, light source).

Two difficulties (:data:`DIFFICULTIES`, selectable by name):

- ``easy``: the original scenes. Every nuisance (sequence level, frame gain, shading, cast
  shadows, most texture) is common to all bands and cancels in any ratio; the only colour
  nuisance is a per-sequence band gain constant over the image; the target is near the
  centre. One centre-minus-border log ratio and one threshold classify oil-on-soil.
- ``hard`` (the default): adds nuisances that do *not* cancel in ratios, each a physical
  effect of field acquisition: wet-soil patches and dry/wet transitions (water absorbs more
  at longer wavelengths), iron-oxide and organic-matter patches (change blue/red and
  NIR/red), vegetation and litter cover (raise red edge and NIR), bluish skylight in cast
  shadows, per-band vignetting (one lens per band), sub-pixel band-to-band misregistration
  and specular glints that saturate the bands with the highest gain; the target varies in
  position, size, shape and thickness, including thin sheens of weak spectral contrast.

``easy`` reproduces the original generator bit for bit: the added nuisances draw from a
separate random stream, so the original stream is consumed exactly as before.

The physics is modelled as described; the generator was not tuned to reproduce Table I.

One job per module: ``difficulty`` (the knobs), ``acquisition`` (Eq. 1 and the nuisances shared by
the scenes), ``oil_on_soil`` and ``water_on_grass`` (the scenes), ``registry`` (scene by sensor),
``sides`` (train, validation and held-out sides), ``baselines`` (single-ratio rules).
"""
from __future__ import annotations

from .acquisition import DN_MAX, smooth_field
from .baselines import best_threshold, ratio_rule_baseline, ratio_statistics, rule_accuracy
from .difficulty import (DEFAULT_DIFFICULTY, DIFFICULTIES, EASY, GENERATOR_VERSION, HARD, Difficulty, difficulty_record,
                         resolve_difficulty)
from .oil_on_soil import oil_on_soil
from .registry import CLASS_NAMES, SCENARIOS, SCENES, Scene, generate
from .sides import SESSIONS_PER_CHUNK, SIDES, SyntheticSplit, chunk_size, generate_side, generate_split, regenerate, side_view
from .water_on_grass import LIGHTS, water_on_grass

__all__ = ["CLASS_NAMES", "DEFAULT_DIFFICULTY", "DIFFICULTIES", "DN_MAX", "EASY", "GENERATOR_VERSION", "HARD", "LIGHTS",
           "SCENARIOS", "SCENES", "SESSIONS_PER_CHUNK", "SIDES", "Difficulty", "Scene", "SyntheticSplit", "best_threshold",
           "chunk_size", "difficulty_record", "generate", "generate_side", "generate_split", "oil_on_soil",
           "ratio_rule_baseline", "ratio_statistics", "regenerate", "resolve_difficulty", "rule_accuracy", "side_view",
           "smooth_field", "water_on_grass"]
