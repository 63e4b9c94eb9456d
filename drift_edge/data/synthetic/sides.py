"""Train, validation and held-out sides generated apart, from disjoint sessions, chunk by chunk
into one array; a side as a view; the exact data of a recorded spec."""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dataclass_field

import numpy as np

from ...bands import get_sensor
from ...errors import BadInput
from ..backing import allocate
from .difficulty import GENERATOR_VERSION, Difficulty, difficulty_record, resolve_difficulty
from .registry import CLASS_NAMES, _scenario

SESSIONS_PER_CHUNK = 6          # whole sessions (oil-on-soil) / (session, light) groups per chunk
SIDES = {"train": 0, "test": 1, "val": 2}


def chunk_size(difficulty=None) -> int:
    """Samples per independently seeded chunk of :func:`generate_side`: whole sessions of six
    sequences (both scenarios), ``SESSIONS_PER_CHUNK`` of them."""
    return SESSIONS_PER_CHUNK * 6 * resolve_difficulty(difficulty).frames_per_sequence


@dataclass
class SyntheticSplit:
    """Train, validation and test sides generated apart (:func:`generate_split`). ``x, y,
    sequences`` hold the sides in that order; ``train_idx``/``val_idx``/``test_idx`` index them
    (``val_idx`` empty when the spec has no validation side: validation is then carved from the
    training side); ``spec`` regenerates the same data (:func:`regenerate`)."""
    x: np.ndarray
    y: np.ndarray
    sequences: np.ndarray
    class_names: list
    train_idx: np.ndarray
    test_idx: np.ndarray
    extras: dict
    spec: dict
    val_idx: np.ndarray = dataclass_field(default_factory=lambda: np.arange(0))

    @property
    def source(self) -> str:
        s = self.spec
        d = s["difficulty"] if isinstance(s["difficulty"], str) else "custom"
        val = f"val={s['n_val']}," if s.get("n_val") else ""
        return (f"synthetic:{self.extras['scenario']}(train={s['n_train']},{val}test={s['n_test']},seed={s['seed']},"
                f"difficulty={d},v{s['generator_version']})")


def generate_side(sensor: str, side: str, n_samples: int, size=(32, 32), seed: int = 42,
                  difficulty: Difficulty | str | None = None, out: np.ndarray | None = None):
    """One side (``"train"``, ``"val"`` or ``"test"``) of :func:`generate_split` alone, e.g. the held-out
    set without its training side: ``(X, y, sequences, class_names, extras)``.

    A side is a concatenation of chunks of whole sessions (:func:`chunk_size` samples), chunk
    ``c`` generated with the seed ``(seed, side, c)`` and its sessions numbered from
    ``c * SESSIONS_PER_CHUNK``; chunks are generated whole and the last one cut, so a side of
    ``n`` samples is a prefix of a larger one. Sequence ids are prefixed with the side.

    Each chunk is written into ``X`` as it is made (``out``: an ``[n, B, H, W]`` float32 array to
    fill, e.g. a slice of a larger one; default :func:`allocate`), so memory holds one chunk
    besides ``X``."""
    if side not in SIDES:
        raise BadInput(f"side must be one of {', '.join(SIDES)}, got {side!r}")
    if n_samples < 1:
        raise BadInput(f"n_samples must be >= 1, got {n_samples}")
    scenario, fn = _scenario(sensor)
    diff = resolve_difficulty(difficulty)
    size = tuple(int(v) for v in size)
    cs = chunk_size(diff)
    n = n_samples
    x, ys, qs, exs = out, [], [], []
    for c in range(int(np.ceil(n / cs))):
        cx, cy, cq, cex = fn(cs, size, (seed, SIDES[side], c), diff, session_offset=c * SESSIONS_PER_CHUNK)
        take = min(cs, n - c * cs)
        if x is None:
            x = allocate((n,) + cx.shape[1:], cx.dtype)
        if x.shape != (n,) + cx.shape[1:]:
            raise BadInput(f"generate_side: out has shape {list(x.shape)}, the side is {[n, *cx.shape[1:]]}")
        x[c * cs:c * cs + take] = cx[:take]
        ys.append(cy[:take])
        qs.append(cq[:take])
        exs.append({k: v[:take] for k, v in cex.items()})
        del cx
    y = np.concatenate(ys)
    q = np.array([f"{side}/{s}" for s in np.concatenate(qs)])
    ex = {k: np.concatenate([e[k] for e in exs]) for k in exs[0]}
    ex["side"] = np.full(n, side)
    ex["scenario"] = scenario
    ex["difficulty"] = difficulty_record(diff)
    return x, y, q, list(CLASS_NAMES[scenario]), ex


def generate_split(sensor: str, n_train: int, n_test: int, size=(32, 32), seed: int = 42,
                   difficulty: Difficulty | str | None = None, train_only: bool = False,
                   n_val: int = 0) -> SyntheticSplit:
    """Train, validation and test sides of chosen sizes, generated from disjoint sessions (so no
    sequence, and not even a session, straddles the sides) with independent random streams: no
    side depends on another's size, and a larger side extends a smaller one
    (:func:`generate_side`). ``n_val`` 0 (the default): no validation side; carve one from the
    train side by sequence as usual (``stratified_group_split``). Sizes are used as given:
    multiples of ``6 * frames_per_sequence`` (24 hard, 48 easy) keep the classes exactly balanced.

    The sides are written chunk by chunk into one array (:func:`allocate`), train, then
    validation, then test, so each side is a contiguous range (:func:`side_view`).
    ``train_only``: the training and validation sides alone (what training needs); ``test_idx``
    is empty and the spec still names ``n_test`` (no other side depends on it)."""
    if n_train < 1 or n_test < 1:
        raise BadInput(f"n_train and n_test must be >= 1, got {n_train}, {n_test}")
    if isinstance(n_val, bool) or not isinstance(n_val, (int, np.integer)) or n_val < 0:
        raise BadInput(f"n_val must be an integer >= 0, got {n_val!r}")
    diff = resolve_difficulty(difficulty)
    size = tuple(int(v) for v in size)
    bands = len(get_sensor(sensor).band_names)
    n_made = 0 if train_only else n_test
    x = allocate((n_train + n_val + n_made, bands) + size)
    parts = [generate_side(sensor, "train", n_train, size, seed, diff, out=x[:n_train])[1:]]
    if n_val:
        parts.append(generate_side(sensor, "val", n_val, size, seed, diff, out=x[n_train:n_train + n_val])[1:])
    if not train_only:
        parts.append(generate_side(sensor, "test", n_test, size, seed, diff, out=x[n_train + n_val:])[1:])
    names = parts[0][2]
    first = parts[0][3]
    extras = {k: (np.concatenate([p[3][k] for p in parts]) if isinstance(v, np.ndarray) else v)
              for k, v in first.items()}
    spec = {"kind": "synthetic-split", "generator_version": GENERATOR_VERSION, "sensor": sensor,
            "n_train": int(n_train), "n_test": int(n_test), "size": list(size), "seed": int(seed),
            "difficulty": difficulty_record(diff)}
    if n_val:
        spec["n_val"] = int(n_val)      # absent, not 0: specs written before the validation side still match
    start = n_train + n_val
    return SyntheticSplit(x=x, y=np.concatenate([p[0] for p in parts]),
                          sequences=np.concatenate([p[1] for p in parts]), class_names=names,
                          train_idx=np.arange(n_train), val_idx=np.arange(n_train, start),
                          test_idx=np.arange(start, start + n_made), extras=extras, spec=spec)


def side_view(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``x[idx]``, as a view (no copy) when ``idx`` is a contiguous increasing range, as the
    sides of a :class:`SyntheticSplit` are."""
    idx = np.asarray(idx)
    if idx.ndim == 1 and idx.size and np.all(np.diff(idx) == 1):
        return x[int(idx[0]):int(idx[-1]) + 1]
    return x[idx]


def regenerate(spec: dict, train_only: bool = False) -> SyntheticSplit:
    """The exact data of a :class:`SyntheticSplit` from its ``spec`` (as stored in a
    checkpoint's train_info)."""
    if spec.get("kind") != "synthetic-split":
        raise BadInput(f"not a synthetic split spec: {spec!r}")
    if spec.get("generator_version") != GENERATOR_VERSION:
        raise BadInput(f"spec was written by synthetic generator v{spec.get('generator_version')}, "
                       f"this is v{GENERATOR_VERSION}: the scenes differ")
    return generate_split(spec["sensor"], spec["n_train"], spec["n_test"], tuple(spec["size"]), spec["seed"],
                          spec["difficulty"], train_only=train_only, n_val=spec.get("n_val", 0))
