"""Deploy-side loader: classify raw-band arrays with an exported artifact.

Only numpy and the standard library are imported here; the runtime an artifact needs
(``onnxruntime``, ``torch`` for TorchScript and ``.pt2``, ``openvino``) is imported lazily.
Neither the training code nor ``drift_edge.models`` is ever imported.

    from drift_edge.runtime import load
    clf = load("exports/tiny/drift/manifest.json")          # or an export folder, or model.onnx
    pred = clf.predict(x)   # x: float32 [N, B, H, W] or [B, H, W], reflectance (DN / 65535)
    pred.labels, pred.probabilities                          # class names, softmax [N, C]

Integrity (:mod:`drift_edge.artifacts`): from a manifest, or an artifact with a ``manifest.json``
beside the path you gave that lists it, the artifact must lie inside its export folder (real
paths: no symlink out) and match the manifest's sha256 and size, and an ONNX or OpenVINO file
must hold the graph its record's precision says (quantised ops for an int8 record, none for
fp32), else ``IntegrityError`` / ``ContainmentError`` (exit 2). A bare artifact no manifest lists
cannot be verified (its own metadata cannot hold its own hash): it is loaded from its embedded
metadata with ``verified`` False, for ad-hoc use only; ``bench``, ``check``, ``robustness`` and
``report`` never use one. The session (threads, options) is
:func:`drift_edge.backends.open_session` (one backend per runtime), the same one the benchmark times.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .artifacts import (  # noqa: F401
    MANIFEST,
    ONNX_METADATA_KEY,
    TS_EXTRA_FILE,
    Artifact,
    ContainmentError,
    IntegrityError,
    check_external_data,
    read_metadata,
    resolve,
    runtime_of,
)
from .errors import BadInput
from .backends import Session, open_session

#: largest |normalised input| accepted: beyond it float32 arithmetic inside the model overflows
MAX_NORMALISED = 1e30


@dataclass
class Prediction:
    class_names: list[str]
    probabilities: np.ndarray      # [N, C] (or [C] for a single [B, H, W] image), softmax
    logits: np.ndarray
    indices: np.ndarray            # arg-max class index per sample
    labels: list[str] | str        # class name per sample (a str for a single image)

    def to_dict(self) -> dict:
        return {"class_names": self.class_names, "labels": self.labels,
                "probabilities": self.probabilities.tolist()}


#: most samples :meth:`Classifier.predict` hands the runtime in one call (memory bounded for any N)
CHUNK = 64


def softmax(logits: np.ndarray) -> np.ndarray:
    z = np.asarray(logits, np.float64)
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return (e / e.sum(axis=-1, keepdims=True)).astype(np.float32)


# ---------------------------------------------------------------- classifier
class Classifier:
    """A loaded artifact. ``predict(x)`` validates and classifies raw-band arrays; ``session.run``
    is the bare runtime call (no checks), which the benchmark times beside ``predict``."""

    def __init__(self, artifact: Artifact, session: Session, metadata: dict):
        self.artifact = artifact
        self.session = session
        self.metadata = metadata
        self.path = artifact.path
        self.runtime = artifact.runtime
        self.precision = artifact.precision
        self.verified = artifact.verified
        self.manifest = artifact.manifest
        spec = metadata["input"]
        self.input_name = spec.get("name", "bands")
        self.n_bands = int(spec["shape"][1])
        self.size = tuple(int(v) for v in spec["shape"][2:4])
        self.band_names = list(spec.get("band_names") or [])
        self.class_names = list(metadata["class_names"])
        norm = metadata.get("normalization") or {}
        mean, std = norm.get("band_mean"), norm.get("band_std")
        self._norm = (0.0, 1.0)
        if isinstance(mean, list) and isinstance(std, list) and len(mean) == len(std) == self.n_bands:
            self._norm = (max(abs(float(m)) for m in mean), min(abs(float(v)) for v in std) or 1.0)

    def check_input(self, x) -> tuple[np.ndarray, bool]:
        x = np.asarray(x)
        single = x.ndim == 3
        if single:
            x = x[None]
        want = f"[N, {self.n_bands}, {self.size[0]}, {self.size[1]}]"
        if x.ndim != 4:
            raise BadInput(f"expected a raw-band array {want} or [B, H, W], got shape {list(x.shape)}")
        if x.shape[1] != self.n_bands:
            names = f" ({', '.join(self.band_names)})" if self.band_names else ""
            raise BadInput(f"expected {self.n_bands} bands{names}, got {x.shape[1]} (shape {list(x.shape)})")
        if tuple(x.shape[2:]) != self.size:
            raise BadInput(f"expected {self.size[0]}x{self.size[1]} pixels, got {x.shape[2]}x{x.shape[3]}; "
                           "resize or tile the capture first")
        if x.shape[0] == 0:
            raise BadInput("empty batch")
        if not np.issubdtype(x.dtype, np.floating):
            raise BadInput(f"expected float reflectance (DN / 65535), got dtype {x.dtype}; "
                           "for 16-bit DN pass x.astype(np.float32) / 65535")
        x = np.ascontiguousarray(x, dtype=np.float32)
        if not np.isfinite(x).all():
            bad = int((~np.isfinite(x)).sum())
            raise BadInput(f"input holds {bad} NaN/Inf values; mask or fill them before classifying")
        peak = float(np.abs(x).max())
        if (peak + self._norm[0]) / self._norm[1] > MAX_NORMALISED:
            raise BadInput(f"input values up to {peak:.3g} overflow float32 once normalised; expected "
                           "reflectance (DN / 65535, about 0..1)")
        return x, single

    def _logits(self, x: np.ndarray) -> np.ndarray:
        """The runtime's logits, :data:`CHUNK` samples per call: a runtime holds every activation
        of the batch it is given, so one call on a large N needs about ten times the input's
        memory; in chunks, memory is bounded whatever N (a robot classifying a whole flight)."""
        c = len(self.class_names)
        out = np.empty((len(x), c), np.float32)
        for i in range(0, len(x), CHUNK):
            part = x[i:i + CHUNK]
            got = np.asarray(self.session.run(part), np.float32)
            if got.ndim != 2 or got.shape != (len(part), c):
                raise BadInput(f"{self.path}: the model returned logits of shape {list(got.shape)} for {len(part)} "
                               f"input(s); expected [{len(part)}, {c}] (one row per input, one column per class): "
                               "the artifact does not match its metadata; re-export it")
            out[i:i + len(part)] = got
        if not np.isfinite(out).all():
            raise BadInput(f"the model's output overflows float32 (not finite) for this input (max |x| "
                           f"{float(np.abs(x).max()):.3g}); expected reflectance (DN / 65535, about 0..1)")
        return out

    def logits(self, x) -> np.ndarray:
        x, single = self.check_input(x)
        out = self._logits(x)
        return out[0] if single else out

    def predict(self, x) -> Prediction:
        x, single = self.check_input(x)
        return self._prediction(self._logits(x), single)

    def _prediction(self, logits: np.ndarray, single: bool) -> Prediction:
        probs = softmax(logits)
        idx = probs.argmax(1)
        labels = [self.class_names[i] for i in idx]
        if single:
            return Prediction(self.class_names, probs[0], logits[0], idx[:1], labels[0])
        return Prediction(self.class_names, probs, logits, idx, labels)

    def wrapper_only(self, x, logits: np.ndarray) -> Prediction:
        """Everything :meth:`predict` does around the runtime call (input checks and copy, the
        output check, softmax, arg-max, labels) on given ``logits``: what the benchmark times as
        the wrapper's own cost, apart from the runtime's noise."""
        x, single = self.check_input(x)
        if not np.isfinite(logits).all():
            raise BadInput("the model's output overflows float32 (not finite)")
        return self._prediction(logits, single)

    __call__ = predict


def _metadata(art: Artifact) -> dict:
    """What ``predict`` needs: from the verified manifest (no second parse of a large file), else
    from the artifact's embedded metadata."""
    if art.manifest is not None:
        m = art.manifest
        return {"input": m["input"], "class_names": m["class_names"], "normalization": m.get("normalization"),
                "precision": art.precision}
    return read_metadata(art.path)


def load(path: str | os.PathLike, *, runtime: str | None = None, precision: str | None = None,
         threads: int | None = None, verify: bool = True, allow_failed: bool = False,
         spin: bool = True, allow_code: bool = False) -> Classifier:
    """Load a manifest (file or export folder) or an artifact; see the module docstring.

    From a manifest, only artifacts with status ``ok`` are chosen unless ``allow_failed`` (e.g.
    timing an int8 variant that failed its accuracy tolerance); integrity is checked either way.
    ``threads``: intra-op threads (the runtime's default when None), 1..``backends.thread_limit()``.
    TorchScript and ``.pt2`` run code when loaded: they load only when made by this installation
    for this export (drift_edge.trust: the record's signature) or with ``allow_code=True``. From a
    manifest, the preset, arch and weights kind embedded in the artifact must be the manifest's
    (:meth:`~drift_edge.artifacts.Artifact.check_identity`; code-bearing ones before they load)."""
    from .backends import check_threads
    from .artifacts import embedded_metadata_or_none
    from .catalog import runs_code
    from .trust import require_trusted
    threads = check_threads(threads)
    art = resolve(path, runtime=runtime, precision=precision, allow_failed=allow_failed, verify=verify)
    require_trusted(art.runtime, art.record, str(art.path), allow_code, art.export)
    if art.verified and runs_code(art.runtime):     # the export it was made for, before any of its code runs
        art.check_identity(embedded_metadata_or_none(art.path))
    meta = _metadata(art)
    session = open_session(art, threads=threads, spin=spin)
    check_signature(art, meta, session.info)
    emb = session.info.get("embedded_metadata")      # what was loaded says so too (OpenVINO: its rt_info)
    if emb is None and art.verified and art.runtime == "openvino":
        emb = embedded_metadata_or_none(art.path)
    art.check_identity(emb)
    return Classifier(art, session, meta)


def check_signature(art: Artifact, meta: dict, info: dict) -> None:
    """The metadata ``predict`` goes by (the manifest's, for a verified artifact) must agree with
    the artifact's own: the input shape its graph declares (ONNX, OpenVINO) and the input spec and
    class names embedded in it (ONNX, TorchScript, the library of a .pt2). A manifest that claims
    another input size or class list would have ``predict`` hand the runtime an input it was not
    made for (a ``.pt2`` does not check shapes) or label its outputs wrongly."""
    import json
    want = [int(v) for v in meta["input"]["shape"][1:4]]
    got = info.get("input_shape") or []
    if len(got) == 4 and any(isinstance(g, int) and g != w for g, w in zip(got[1:], want)):
        raise BadInput(f"{art.path}: the artifact's graph takes input {got}, its metadata says "
                       f"[N, {', '.join(map(str, want))}]; the manifest or the file was changed: re-export it")
    raw = info.get("embedded_metadata")
    if not raw or art.manifest is None:
        return
    try:
        emb = json.loads(raw)
    except (TypeError, ValueError):
        raise BadInput(f"{art.path}: its embedded metadata is not valid JSON; re-export it") from None
    shape = ((emb.get("input") or {}).get("shape") or [None])[1:4] if isinstance(emb, dict) else None
    if shape != want or emb.get("class_names") != list(meta["class_names"]):
        raise BadInput(f"{art.path}: its embedded metadata (input {shape}, classes {emb.get('class_names')}) "
                       f"differs from its manifest's (input {want}, classes {list(meta['class_names'])}); "
                       "the manifest or the file was changed: re-export it")


def classify(path: str | os.PathLike, x, **kw) -> Prediction:
    """One-shot: ``load(path, **kw).predict(x)``."""
    return load(path, **kw).predict(x)
