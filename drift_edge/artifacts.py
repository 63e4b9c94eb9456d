"""The one way from an export folder, a manifest or an artifact path to a verified artifact.

Every consumer of an export (``runtime``, the bench runner and worker, ``robustness``, ``check``,
``report`` and export's own re-load) goes through this module, so there is one place to audit:

- **schema**: a manifest is validated when it is read (types, known runtimes and precisions,
  sha256 of 64 hex digits, sizes), and a broken one is refused with the field that is wrong;
- **containment**: the *real* path (``os.path.realpath``) of the manifest, of every artifact, of its
  companion files (OpenVINO's ``.bin``) and of the checkpoint must lie inside the real path of the
  export folder: no absolute paths, no ``..``, no symlink that leaves the folder;
- **integrity**: every record with a file must carry its sha256 and size; a missing or empty hash
  is refused, never skipped. The bytes that are hashed are the bytes that are loaded
  (:meth:`Artifact.read_verified`), so a file swapped after the check is never run;
- **census**: the graph of those bytes must be what the record's precision says
  (:func:`check_census`): an ONNX ``int8-*`` record's file holds quantised ops and an ``fp32`` one
  none, an OpenVINO ``int8-static`` IR holds FakeQuantize or 8-bit constants and a float one none,
  so an int8 record pointing at the fp32 file is refused, never timed and labelled int8;
- **lookup**: the manifest of a bare artifact path is looked up beside the path as the user gave
  it, never beside a symlink's target.

Only the standard library and numpy are imported here; ``onnx`` is imported lazily to read an
ONNX file's metadata and check its external data. What a file declares (its embedded metadata,
an IR's XML) is read by :mod:`drift_edge.embedded`, its graph's census by :mod:`drift_edge.census`.
The checks themselves stay in this one module (about 480 lines) on purpose: it is the one place to audit.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from .census import census_mismatch, onnx_op_types
from .embedded import (ONNX_METADATA_KEY, OPENVINO_RT_KEY, PT2_METADATA_FILE, TS_EXTRA_FILE, load_onnx_proto,
                       parse_ir_xml, read_metadata, runtime_of)
from .errors import BadInput
from .fileio import sha256_file
from .records import (PRECISIONS, RUNTIMES, SHA256_HEX, ArtifactRecord, file_problems, is_int, plain_relative,
                      record_problems)

__all__ = [
    "MANIFEST",
    "ONNX_METADATA_KEY",
    "OPENVINO_RT_KEY",
    "PRECISIONS",
    "PT2_METADATA_FILE",
    "RUNTIMES",
    "TS_EXTRA_FILE",
    "Artifact",
    "ContainmentError",
    "Export",
    "IntegrityError",
    "artifact_bytes",
    "check_census",
    "check_external_data",
    "find_exports",
    "onnx_op_types",
    "open_export",
    "parse_ir_xml",
    "read_metadata",
    "resolve",
    "runtime_of",
    "validate_manifest",
]

MANIFEST = "manifest.json"
#: what an artifact's embedded metadata says of the export it was made for (Artifact.check_identity)
IDENTITY_FIELDS = ("preset", "arch", "weights")


class IntegrityError(BadInput):
    """An artifact does not match the sha256/size its manifest records, or records none."""


class ContainmentError(BadInput):
    """A path in a manifest leaves its export folder."""


def artifact_bytes(rec: ArtifactRecord | dict) -> int:
    """What a manifest's artifact record weighs on disk: its file plus its companions (OpenVINO's
    ``.bin``, which holds the weights of the ``.xml``)."""
    if isinstance(rec, ArtifactRecord):
        return rec.total_bytes
    return int(rec["bytes"]) + sum(int(c.get("bytes") or 0) for c in rec.get("companions") or [])




def check_census(rec: ArtifactRecord, data: bytes, label: str) -> None:
    """IntegrityError (exit 2, one line) where the graph in ``data`` is not of the record's precision
    (:func:`drift_edge.census.census_mismatch`)."""
    why = census_mismatch(rec, data, label)
    if why:
        raise IntegrityError(why)


# ---------------------------------------------------------------- manifest schema
#: an export writes one record per (runtime, precision): 5 runtimes x 4 precisions at the most
MAX_ARTIFACTS = 32


def validate_manifest(m, where: str = "manifest") -> list[str]:
    """Problems with a manifest document (empty when it follows the schema); each artifact record
    is checked by :func:`drift_edge.records.record_problems`, the checks of its fields."""
    if not isinstance(m, dict):
        return [f"{where}: not a JSON object"]
    errs = []
    for k in ("arch", "preset", "weights"):
        if not isinstance(m.get(k), str) or not m.get(k):
            errs.append(f"{where}: {k} must be a non-empty string")
    spec = m.get("input")
    shape = spec.get("shape") if isinstance(spec, dict) else None
    if not (isinstance(shape, list) and len(shape) == 4 and all(is_int(s) and 0 < s <= 1 << 16 for s in shape[1:])):
        errs.append(f"{where}: input.shape must be [N, bands, H, W] with positive integer bands, H and W")
    names = m.get("class_names")
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        errs.append(f"{where}: class_names must be a non-empty list of strings")
    ck = m.get("checkpoint")
    if ck is not None:
        if not isinstance(ck, dict):
            errs.append(f"{where}: checkpoint must be an object")
        else:
            errs += file_problems(ck, f"{where}: checkpoint", need_file=True)
    arts = m.get("artifacts")
    if not isinstance(arts, list):
        return errs + [f"{where}: artifacts must be a list"]
    if len(arts) > MAX_ARTIFACTS:
        return errs + [f"{where}: {len(arts)} artifact records (an export writes at most {MAX_ARTIFACTS}); "
                       "not a manifest drift-edge wrote"]
    seen: set = set()
    for i, a in enumerate(arts):
        w = f"{where}: artifacts[{i}]"
        if isinstance(a, dict):
            key = (a.get("runtime"), a.get("precision"))
            if key in seen:
                errs.append(f"{w}: a second record of {key[0]}:{key[1]} (each runtime and precision is exported once)")
            seen.add(key)
        errs += record_problems(a, w)
    return errs


def _read_manifest(path: Path) -> dict:
    from .fileio import read_json_file
    try:
        m = read_json_file(path, "manifest")
    except BadInput as e:
        raise BadInput(f"{e}; re-run `drift-edge export`") from None
    errs = validate_manifest(m, str(path))
    if errs:
        more = f" (+{len(errs) - 1} more problems)" if len(errs) > 1 else ""
        raise BadInput(f"{errs[0]}{more}; re-run `drift-edge export`")
    return m


# ---------------------------------------------------------------- containment
def _inside(folder_real: str, rel: str, manifest_path: Path) -> Path:
    """The real path of ``rel`` (from a manifest), refused unless it lies inside the folder."""
    if not plain_relative(rel):
        raise ContainmentError(f"{manifest_path}: path {rel!r} is not a plain relative path inside the export "
                               "folder; refused (re-run `drift-edge export`)")
    real = os.path.realpath(os.path.join(folder_real, rel))
    if os.path.commonpath([real, folder_real]) != folder_real or real == folder_real:
        raise ContainmentError(f"{manifest_path}: {rel!r} resolves to {real}, outside the export folder "
                               f"{folder_real} (a symlink that leaves it?); refused")
    return Path(real)


def _verify_file(real: Path, sha256, size_recorded, shown: str) -> None:
    if not real.is_file():
        raise BadInput(f"{shown} is listed in the manifest but does not exist; re-run `drift-edge export`")
    if not isinstance(sha256, str) or not SHA256_HEX.match(sha256):
        raise IntegrityError(f"{shown}: the manifest records no valid sha256 for it; cannot verify, refused")
    size = real.stat().st_size
    if size != size_recorded:
        raise IntegrityError(f"{shown}: size {size} != {size_recorded} bytes in the manifest; the file was "
                             "modified or truncated, re-export it")


def _check_digest(got: str, sha256: str, shown: str) -> None:
    if got != sha256:
        raise IntegrityError(f"{shown}: sha256 {got[:12]}... does not match the manifest's {sha256[:12]}...; "
                             "the file was modified after export, refusing to use it")


# ---------------------------------------------------------------- records and exports
@dataclass(frozen=True)
class Artifact:
    """One artifact file: where it is, what runs it, and whether it was verified.

    ``record`` and ``manifest`` are None for a bare file loaded without a manifest (``verified``
    False; only :func:`drift_edge.runtime.load` allows that, for ad-hoc use)."""
    path: Path                          # real path, inside the export folder when verified
    runtime: str
    precision: str
    verified: bool
    record: ArtifactRecord | None = field(default=None, repr=False)
    export: Export | None = field(default=None, repr=False)
    companions: tuple[Path, ...] = ()   # real paths of companion files (OpenVINO .bin)
    #: what the file must hash to (the record's, or the checkpoint's for eager torch); None: unverified
    sha256: str | None = None

    @property
    def status(self) -> str:
        return "ok" if self.record is None else self.record.status

    @property
    def manifest(self) -> dict | None:
        return self.export.manifest if self.export else None

    @property
    def shown(self) -> str:
        """The artifact's path for messages, as the user gave it: the export folder as given (no
        symlink resolved) and the record's path; the real path of a bare file."""
        if self.export is not None and self.record is not None:
            return str(self.export.folder / self.record.path)
        return str(self.path)

    def read_verified(self) -> bytes:
        """The file's bytes, hashed as they are read: the content that is loaded is the content
        that was checked (a verified artifact is re-checked here, not trusted from before), and
        a manifest record's file must hold the graph its precision says (:func:`check_census`)."""
        data = self.path.read_bytes()
        if self.verified:
            _check_digest(hashlib.sha256(data).hexdigest(), self.sha256, str(self.path))
        if self.record is not None:
            check_census(self.record, data, self.shown)
        return data

    def read_companion(self, i: int = 0) -> bytes:
        data = self.companions[i].read_bytes()
        if self.verified:
            _check_digest(hashlib.sha256(data).hexdigest(), self.record.companions[i].sha256, str(self.companions[i]))
        return data

    def metadata(self) -> dict:
        return read_metadata(self.path)

    def check_identity(self, embedded) -> None:
        """The export the artifact's embedded metadata (a dict, its JSON text, or None where it
        carries none) says it was made for must be the one its manifest describes: preset, arch
        and weights kind, as far as the artifact records them. BadInput (one line, both named)
        otherwise: an artifact of another export (architecture, random-init weights) put in this
        folder under a file name of its own, with a re-hashed manifest. Nothing to compare for an
        artifact no manifest lists."""
        m = self.manifest
        if m is None or embedded is None:
            return
        if isinstance(embedded, (str, bytes)):
            try:
                embedded = json.loads(embedded)
            except (TypeError, ValueError):
                raise BadInput(f"{self.path}: its embedded metadata is not valid JSON; re-export it") from None
        if not isinstance(embedded, dict):
            raise BadInput(f"{self.path}: its embedded metadata is not a JSON object; re-export it")
        keys = [k for k in IDENTITY_FIELDS if k in embedded]
        if any(embedded[k] != m.get(k) for k in keys):
            def show(d):
                return ", ".join(f"{k} {str(d.get(k))[:64]}" for k in keys)
            raise BadInput(f"{self.path}: the artifact was made for another export ({show(embedded)}) than its "
                           f"manifest describes ({show(m)}); a file of another export was put in this folder: "
                           "refused, re-export it")


def embedded_metadata_or_none(path: str | os.PathLike) -> dict | None:
    """:func:`read_metadata`, or None where the artifact carries no readable drift-edge metadata."""
    try:
        return read_metadata(path)
    except BadInput:
        return None


@dataclass(frozen=True)
class Export:
    """An export folder ``<out>/<preset>/<arch>/`` and its validated manifest."""
    folder: Path          # as given (absolute, symlinks not resolved)
    real: str             # os.path.realpath of the folder: the containment root
    manifest_path: Path
    manifest: dict = field(repr=False)
    #: the manifest's artifact records, read once when the export is opened
    records: tuple[ArtifactRecord, ...] = field(default=(), repr=False)

    @property
    def arch(self) -> str:
        return self.manifest["arch"]

    @property
    def preset(self) -> str:
        return self.manifest["preset"]

    @property
    def weights(self) -> str:
        return self.manifest["weights"]

    @property
    def input_shape(self) -> list[int]:
        """``[bands, H, W]`` (no batch)."""
        return [int(s) for s in self.manifest["input"]["shape"][1:]]

    def path_of(self, rel: str) -> Path:
        return _inside(self.real, rel, self.manifest_path)

    def select(self, runtime: str | None = None, precision: str | None = None,
               allow_failed: bool = False) -> ArtifactRecord:
        """The record to load: status ``ok`` (any status with a file when ``allow_failed``),
        matching runtime/precision; ONNX Runtime fp32 first, then TorchScript fp32."""
        recs = [r for r in self.records
                if (r.status == "ok" or (allow_failed and r.has_file))
                and (runtime is None or r.runtime == runtime)
                and (precision is None or r.precision == precision)]
        if not recs:
            have = ", ".join(f"{r.runtime}/{r.precision} ({r.status})" for r in self.records)
            raise BadInput(f"{self.manifest_path}: no usable artifact for runtime={runtime or 'any'} "
                           f"precision={precision or 'any'}; the manifest has: {have or 'none'}")
        for pref in (("onnxruntime", "fp32"), ("torchscript", "fp32")):
            for r in recs:
                if r.key == pref:
                    return r
        return recs[0]

    def artifact(self, rec: ArtifactRecord) -> Artifact:
        """Contain and verify (size now, sha256 when read) one record of this manifest."""
        if not rec.has_file:
            raise BadInput(f"{self.manifest_path}: {rec.path} ({rec.status}) has no file to load")
        real = self.path_of(rec.path)
        _verify_file(real, rec.sha256, rec.bytes, str(self.folder / rec.path))
        comps = []
        for c in rec.companions:
            cr = self.path_of(c.path)
            _verify_file(cr, c.sha256, c.bytes, str(self.folder / c.path))
            comps.append(cr)
        return Artifact(real, rec.runtime, rec.precision, True, rec, self, tuple(comps), rec.sha256)

    def verify(self, rec: ArtifactRecord) -> Artifact:
        """:meth:`artifact` plus a full sha256 of the file (and its companions) now."""
        art = self.artifact(rec)
        _check_digest(sha256_file(art.path), rec.sha256, str(art.path))
        for c, cr in zip(rec.companions, art.companions):
            _check_digest(sha256_file(cr), c.sha256, str(cr))
        return art

    def checkpoint(self) -> Path:
        """The real path of the export's checkpoint, contained and fully verified."""
        ck = self.manifest.get("checkpoint")
        if not ck:
            raise BadInput(f"{self.manifest_path} records no checkpoint; re-run `drift-edge export`")
        real = self.path_of(ck["path"])
        shown = str(self.folder / ck["path"])
        _verify_file(real, ck.get("sha256"), ck.get("bytes"), shown)
        _check_digest(sha256_file(real), ck["sha256"], shown)
        return real


def open_export(path: str | os.PathLike) -> Export:
    """An export folder, or the ``manifest.json`` in one, with its manifest validated."""
    p = Path(os.path.abspath(path))
    if p.is_dir():
        p = p / MANIFEST
    if p.name != MANIFEST:
        raise BadInput(f"{path}: expected an export folder or its {MANIFEST}")
    if not p.is_file():
        raise BadInput(f"{p} does not exist; run `drift-edge export` first")
    folder = p.parent
    real = os.path.realpath(folder)
    if os.path.dirname(os.path.realpath(p)) != real:
        raise ContainmentError(f"{p} is a symlink to a manifest outside its folder; refused")
    m = _read_manifest(p)
    return Export(folder, real, p, m, tuple(ArtifactRecord.from_valid(a) for a in m["artifacts"]))   # validated


def find_exports(root: str | os.PathLike, preset: str, archs=None) -> list[Export]:
    """``<root>/<preset>/<arch>/manifest.json`` for each of ``archs`` (all present when None)."""
    base = Path(root) / preset
    if archs is None:
        folders = sorted(p.parent for p in base.glob(f"*/{MANIFEST}"))
        if not folders:
            raise BadInput(f"no exports for preset {preset} under {Path(root)}/ (looked for {base}/<arch>/{MANIFEST}); "
                           f"run `drift-edge export --preset {preset}` first (bench: or --random-init to time eager "
                           "torch with random weights)")
    else:
        folders = [base / a for a in archs]
        missing = [a for a, f in zip(archs, folders) if not (f / MANIFEST).is_file()]
        if len(missing) == len(folders):
            raise BadInput(f"no exports for preset {preset} under {Path(root)}/ (looked for {base}/<arch>/{MANIFEST}); "
                           f"run `drift-edge export --preset {preset}` first (bench: or --random-init to time eager "
                           "torch with random weights)")
        if missing:
            raise BadInput(f"no export for {', '.join(missing)} (preset {preset}) under {base}; "
                           f"run `drift-edge export --preset {preset}`")
    out = []
    for f in folders:
        e = open_export(f)
        if e.preset != preset or e.arch != f.name:
            raise BadInput(f"{e.manifest_path} describes {e.preset}/{e.arch}, not {preset}/{f.name}")
        out.append(e)
    return out


def resolve(path: str | os.PathLike, *, runtime: str | None = None, precision: str | None = None,
            allow_failed: bool = False, verify: bool = True) -> Artifact:
    """A manifest (file or export folder) or an artifact path -> :class:`Artifact`.

    For an artifact path, the manifest is looked up beside the path as given; if it lists the
    file, the file is contained and verified against it (a symlink leaving the folder is refused).
    A file no manifest lists is returned unverified (``verify=False`` skips the lookup)."""
    p = Path(os.path.abspath(path))
    if p.is_dir() or p.name == MANIFEST:
        e = open_export(p)
        return e.artifact(e.select(runtime, precision, allow_failed))
    if not p.is_file():
        raise BadInput(f"{path} does not exist")
    rt = runtime_of(p)
    if runtime is not None and runtime != rt:
        raise BadInput(f"{path} is a {rt} artifact, not {runtime}")
    beside = p.parent / MANIFEST
    if verify and beside.is_file():
        e = open_export(beside)
        rec = next((r for r in e.records if os.path.normpath(r.path) == p.name), None)
        if rec is not None:
            if precision is not None and rec.precision != precision:
                raise BadInput(f"{path} is {rec.precision}, not {precision}")
            return e.artifact(rec)
    meta = read_metadata(p)
    prec = meta.get("precision", "fp32")
    comps = ()
    if rt == "openvino":
        comps = (Path(os.path.realpath(p.with_suffix(".bin"))),)
    return Artifact(Path(os.path.realpath(p)), rt, prec, False, None, None, comps)


# ---------------------------------------------------------------- external data (containment)
def _onnx_tensors(graph):
    yield from graph.initializer
    for sp in graph.sparse_initializer:
        yield sp.values
        yield sp.indices
    for node in graph.node:
        yield from _node_tensors(node)


def _node_tensors(node):
    for a in node.attribute:
        if a.HasField("t"):
            yield a.t
        yield from a.tensors
        if a.HasField("g"):
            yield from _onnx_tensors(a.g)
        for g in a.graphs:
            yield from _onnx_tensors(g)


def check_external_data(path: str | os.PathLike, proto=None) -> list[str]:
    """Refuse ONNX external-data locations that leave the model's folder (absolute paths, ``..``,
    symlinks pointing out), in the main graph, its subgraphs and its local functions. Returns the
    external files referenced."""
    import onnx

    path = Path(path)
    proto = proto if proto is not None else load_onnx_proto(path)
    base = os.path.realpath(path.parent)
    tensors = list(_onnx_tensors(proto.graph))
    for fn in proto.functions:
        for node in fn.node:
            tensors += list(_node_tensors(node))
    files = []
    for t in tensors:
        if t.data_location != onnx.TensorProto.EXTERNAL:
            continue
        loc = {e.key: e.value for e in t.external_data}.get("location", "")
        try:
            _inside(base, loc, path)
        except ContainmentError:
            raise BadInput(f"{path}: external data {loc!r} of tensor {t.name!r} points outside the "
                           "model's directory; refused") from None
        files.append(loc)
    return sorted(set(files))
