"""Deploy-side loader: classify raw-band arrays with an exported artifact.

Only numpy, json, hashlib and zipfile are imported here; ``onnxruntime`` (plus ``onnx`` for the
external-data check) or ``torch`` is imported lazily, only for the runtime an artifact needs.
Neither the training code nor ``drift_edge.models`` is ever imported.

    from drift_edge.runtime import load
    clf = load("exports/tiny/drift/manifest.json")          # or a model.onnx / model.ts path
    pred = clf.predict(x)   # x: float32 [N, B, H, W] or [B, H, W], reflectance (DN / 65535)
    pred.labels, pred.probabilities                          # class names, softmax [N, C]

Integrity: given a manifest (or an artifact with a ``manifest.json`` beside it that lists it),
the artifact's sha256 and size must match the manifest, else ``IntegrityError``. A bare artifact
with no manifest cannot be verified (its own metadata cannot hold its own hash); it is loaded
from its embedded metadata and ``verified`` is False. ONNX external-data locations must stay
inside the model's directory.
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import BadInput

TS_EXTRA_FILE = "drift_edge.json"
ONNX_METADATA_KEY = "drift_edge"
MANIFEST = "manifest.json"
_PREFERENCE = (("onnxruntime", "fp32"), ("torchscript", "fp32"))


class IntegrityError(BadInput):
    """An artifact does not match the sha256/size its manifest records."""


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


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def softmax(logits: np.ndarray) -> np.ndarray:
    z = np.asarray(logits, np.float64)
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return (e / e.sum(axis=-1, keepdims=True)).astype(np.float32)


def runtime_of(path: Path) -> str:
    s = Path(path).name
    if s.endswith(".onnx"):
        return "onnxruntime"
    if s.endswith(".ts") or s.endswith(".pt") or s.endswith(".torchscript"):
        return "torchscript"
    raise BadInput(f"{path}: unknown artifact type (expected .onnx or .ts)")


# ---------------------------------------------------------------- metadata without a runtime
def read_metadata(path: str | os.PathLike) -> dict:
    """The metadata embedded in an artifact, read without loading it into a runtime."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"artifact {path} does not exist")
    if runtime_of(path) == "torchscript":
        try:
            with zipfile.ZipFile(path) as z:
                names = [n for n in z.namelist() if n.endswith(f"/extra/{TS_EXTRA_FILE}")]
                if not names:
                    raise BadInput(f"{path}: no embedded drift-edge metadata ({TS_EXTRA_FILE})")
                raw = z.read(names[0])
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise BadInput(f"{path}: corrupt or not a TorchScript archive ({type(e).__name__})") from None
    else:
        proto = _load_onnx_proto(path)
        props = {p.key: p.value for p in proto.metadata_props}
        if ONNX_METADATA_KEY not in props:
            raise BadInput(f"{path}: no embedded drift-edge metadata (metadata_props[{ONNX_METADATA_KEY!r}])")
        raw = props[ONNX_METADATA_KEY]
    try:
        meta = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise BadInput(f"{path}: embedded metadata is not valid JSON") from None
    if not isinstance(meta, dict) or "input" not in meta or "class_names" not in meta:
        raise BadInput(f"{path}: embedded metadata lacks the input spec or class names")
    return meta


def _load_onnx_proto(path: Path):
    try:
        import onnx
        return onnx.load(str(path), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - protobuf DecodeError and friends
        raise BadInput(f"{path}: corrupt or not an ONNX model ({type(e).__name__})") from None


def _onnx_tensors(graph):
    yield from graph.initializer
    for sp in graph.sparse_initializer:
        yield sp.values
        yield sp.indices
    for node in graph.node:
        for a in node.attribute:
            if a.HasField("t"):
                yield a.t
            yield from a.tensors
            if a.HasField("g"):
                yield from _onnx_tensors(a.g)
            for g in a.graphs:
                yield from _onnx_tensors(g)


def check_external_data(path: str | os.PathLike, proto=None) -> list[str]:
    """Refuse ONNX external-data locations that leave the model's directory (absolute paths,
    ``..``, symlinks pointing out). Returns the external files referenced."""
    import onnx

    path = Path(path)
    proto = proto if proto is not None else _load_onnx_proto(path)
    base = path.resolve().parent
    files = []
    for t in _onnx_tensors(proto.graph):
        if t.data_location != onnx.TensorProto.EXTERNAL:
            continue
        loc = {e.key: e.value for e in t.external_data}.get("location", "")
        target = (base / loc).resolve()
        if not loc or os.path.isabs(loc) or not target.is_relative_to(base):
            raise BadInput(f"{path}: external data {loc!r} of tensor {t.name!r} points outside the "
                           f"model's directory; refused")
        files.append(loc)
    return sorted(set(files))


# ---------------------------------------------------------------- manifest and integrity
def _read_manifest(path: Path) -> dict:
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BadInput(f"{path}: not a readable manifest ({type(e).__name__})") from None
    if not isinstance(m, dict) or not isinstance(m.get("artifacts"), list):
        raise BadInput(f"{path}: not a drift-edge manifest (no artifacts list)")
    return m


def _artifact_path(manifest_path: Path, rec: dict) -> Path:
    rel = rec.get("path", "")
    base = manifest_path.resolve().parent
    p = (base / rel).resolve()
    if not rel or os.path.isabs(rel) or not p.is_relative_to(base):
        raise BadInput(f"{manifest_path}: artifact path {rel!r} leaves the export directory; refused")
    return p


def verify_artifact(path: Path, rec: dict) -> None:
    """sha256 and size of ``path`` must equal the manifest record's."""
    if not path.is_file():
        raise FileNotFoundError(f"artifact {path} listed in the manifest does not exist")
    if rec.get("bytes") is not None and path.stat().st_size != rec["bytes"]:
        raise IntegrityError(f"{path}: size {path.stat().st_size} != {rec['bytes']} bytes in the manifest; "
                             "the file was modified or truncated, re-export it")
    if not rec.get("sha256"):
        raise IntegrityError(f"{path}: the manifest records no sha256 for it; cannot verify")
    got = _sha256(path)
    if got != rec["sha256"]:
        raise IntegrityError(f"{path}: sha256 {got[:12]}... does not match the manifest's "
                             f"{rec['sha256'][:12]}...; the file was modified, refusing to load it")


def select_artifact(manifest: dict, runtime: str | None = None, precision: str | None = None,
                    allow_failed: bool = False) -> dict:
    """The artifact to load: status ``ok`` (any status with a file when ``allow_failed``),
    matching runtime/precision; ONNX Runtime fp32 first, then TorchScript fp32."""
    recs = [r for r in manifest["artifacts"] if (r.get("status", "ok") == "ok" or (allow_failed and r.get("sha256")))
            and (runtime is None or r.get("runtime") == runtime)
            and (precision is None or r.get("precision") == precision)]
    if not recs:
        have = ", ".join(f"{r.get('runtime')}/{r.get('precision')} ({r.get('status')})" for r in manifest["artifacts"])
        raise BadInput(f"no usable artifact for runtime={runtime or 'any'} precision={precision or 'any'}; "
                       f"the manifest has: {have or 'none'}")
    for pref in _PREFERENCE:
        for r in recs:
            if (r.get("runtime"), r.get("precision")) == pref:
                return r
    return recs[0]


# ---------------------------------------------------------------- classifier
class Classifier:
    """A loaded artifact. ``predict(x)`` validates and classifies raw-band arrays."""

    def __init__(self, path: Path, metadata: dict, *, verified: bool, threads: int | None = None,
                 manifest: dict | None = None):
        self.path = Path(path)
        self.metadata = metadata
        self.manifest = manifest
        self.verified = verified
        self.runtime = runtime_of(self.path)
        spec = metadata["input"]
        self.input_name = spec.get("name", "bands")
        self.n_bands = int(spec["shape"][1])
        self.size = tuple(int(v) for v in spec["shape"][2:4])
        self.band_names = list(spec.get("band_names") or [])
        self.class_names = list(metadata["class_names"])
        self.precision = metadata.get("precision", "fp32")
        self._run = self._load_onnx(threads) if self.runtime == "onnxruntime" else self._load_torchscript(threads)

    def _load_onnx(self, threads):
        proto = _load_onnx_proto(self.path)
        check_external_data(self.path, proto)
        import onnxruntime as ort
        so = ort.SessionOptions()
        if threads:
            so.intra_op_num_threads = int(threads)
            so.inter_op_num_threads = 1
        try:
            sess = ort.InferenceSession(str(self.path), sess_options=so, providers=["CPUExecutionProvider"])
        except Exception as e:  # noqa: BLE001 - ORT raises its own Fail/InvalidGraph types
            raise BadInput(f"{self.path}: ONNX Runtime cannot load it: {str(e).splitlines()[0][:200]}") from None
        inputs = sess.get_inputs()
        if len(inputs) != 1:
            raise BadInput(f"{self.path}: expected one input, the model has {len(inputs)}")
        name, out = inputs[0].name, sess.get_outputs()[0].name
        return lambda x: sess.run([out], {name: x})[0]

    def _load_torchscript(self, threads):
        import torch
        if threads:
            torch.set_num_threads(int(threads))
        try:
            module = torch.jit.load(str(self.path), map_location="cpu")
        except Exception as e:  # noqa: BLE001 - RuntimeError on corrupt archives
            raise BadInput(f"{self.path}: TorchScript cannot load it: {str(e).splitlines()[0][:200]}") from None
        module.eval()

        def run(x):
            with torch.no_grad():
                return module(torch.from_numpy(x)).numpy()
        return run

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
        return x, single

    def logits(self, x) -> np.ndarray:
        x, single = self.check_input(x)
        out = np.asarray(self._run(x), np.float32)
        return out[0] if single else out

    def predict(self, x) -> Prediction:
        x, single = self.check_input(x)
        logits = np.asarray(self._run(x), np.float32)
        probs = softmax(logits)
        idx = probs.argmax(1)
        labels = [self.class_names[i] for i in idx]
        if single:
            return Prediction(self.class_names, probs[0], logits[0], idx[:1], labels[0])
        return Prediction(self.class_names, probs, logits, idx, labels)

    __call__ = predict


def load(path: str | os.PathLike, *, runtime: str | None = None, precision: str | None = None,
         threads: int | None = None, verify: bool = True, allow_failed: bool = False) -> Classifier:
    """Load a manifest (file or export directory) or an artifact; see the module docstring.

    From a manifest, only artifacts with status ``ok`` are chosen unless ``allow_failed`` (e.g.
    timing an int8 variant that failed its accuracy tolerance); integrity is checked either way."""
    path = Path(path)
    if path.is_dir():
        path = path / MANIFEST
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    if path.name.endswith(".json"):
        manifest = _read_manifest(path)
        rec = select_artifact(manifest, runtime, precision, allow_failed)
        art = _artifact_path(path, rec)
        verify_artifact(art, rec)
        return Classifier(art, read_metadata(art), verified=True, threads=threads, manifest=manifest)
    runtime_of(path)
    sibling = path.resolve().parent / MANIFEST
    rec, manifest = None, None
    if verify and sibling.is_file():
        manifest = _read_manifest(sibling)
        rec = next((r for r in manifest["artifacts"] if r.get("path") == path.name), None)
    if rec is not None:
        verify_artifact(path.resolve(), rec)
    meta = read_metadata(path)
    return Classifier(path, meta, verified=rec is not None, threads=threads, manifest=manifest)


def classify(path: str | os.PathLike, x, **kw) -> Prediction:
    """One-shot: ``load(path, **kw).predict(x)``."""
    return load(path, **kw).predict(x)
