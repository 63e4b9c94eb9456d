"""The report's data model: one :class:`MeasuredVariant` per host, preset, arch, runtime and
precision, joined from bench results and manifest records, and the one p50 rule every table,
plot and summary takes a latency by (:func:`p50_of`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..catalog import host_latency_note
from ..models import list_models
from ..records import RANDOM_SAFE
from .merge import find_artifact, records_of, variant_key, variant_label


@dataclass
class MeasuredVariant:
    """One variant as the report sees it: its bench results per thread count on one host, and what
    its manifest says of it (status, retention, census). Not an artifact to run: that is
    :class:`drift_edge.deployed.Deployed`."""
    host: str
    preset: str
    arch: str
    runtime: str
    precision: str
    status: str = "ok"
    error: str | None = None
    bytes: int | None = None
    int8_mac_share: float | None = None
    accuracy: float | None = None
    accuracy_delta: float | None = None
    top1_agreement: float | None = None
    weights: str = "unknown"
    reference: bool = False
    by_threads: dict[int, dict] = field(default_factory=dict)
    retention: dict | None = None              # drift_edge.retention of the export (bf16/int8 records)
    execution_precision: str | None = None     # what the runtime reports it runs (OpenVINO: bf16 on AMX hosts)
    int8_float_precision: str | None = None    # OpenVINO int8: what its float parts run in
    float_conv_unexpected: int | None = None   # ONNX Runtime: float convolutions its optimiser kept
    compiled_for_threads: int | None = None    # pt2: the thread count the package was compiled for
    cpu_isa: str | None = None                 # pt2: the vector ISA the package was compiled for
    compile_s: float | None = None             # pt2: seconds AOTInductor took
    latency_note: str | None = None            # measured off its target CPU (catalog.latency_note): never ranked
    accuracy_source: str | None = None         # where its accuracy comes from (report.measured: MEASURED / CLAIMED)

    @property
    def label(self) -> str:
        return variant_label(self.runtime, self.precision) + (f" ({self.latency_note})" if self.latency_note else "")

    @property
    def runtime_label(self) -> str:
        """The runtime's name, with the note of a latency measured off its target CPU."""
        return variant_label(self.runtime, "").strip() + (f" ({self.latency_note})" if self.latency_note else "")

    @property
    def sort_key(self) -> tuple:
        names = list_models()
        a = names.index(self.arch) if self.arch in names else len(names)
        return (self.host, self.preset, a, self.arch) + variant_key(self.runtime, self.precision)

    def best(self) -> tuple[int, dict] | None:
        """(threads, record) with the lowest p50 among successful measurements at thread counts
        the host really has (an oversubscribed count is never the best)."""
        ok = [(t, r) for t, r in self.by_threads.items() if is_measured(r) and not r.get("oversubscribed")]
        return min(ok, key=lambda tr: (tr[1]["p50_ms"], tr[0])) if ok else None

    def fastest_timed(self) -> tuple[int, dict] | None:
        """Like :meth:`best`, also for a variant whose status is not ok (its latency is real)."""
        ok = [(t, r) for t, r in self.by_threads.items() if is_timed(r) and not r.get("oversubscribed")]
        return min(ok, key=lambda tr: (tr[1]["p50_ms"], tr[0])) if ok else None


def is_timed(r: dict) -> bool:
    """A latency was measured (the variant may still have failed its accuracy tolerance: its
    latency is shown, so a user can weigh the speed against the loss). With :func:`is_measured`, the
    one rule by which every table, plot and summary of the report takes a p50 (:func:`p50_of`)."""
    p = r.get("p50_ms")
    return (r.get("status") != "failed-bench" and isinstance(p, (int, float)) and not isinstance(p, bool)
            and p > 0)


def is_measured(r: dict) -> bool:
    """A latency was measured and the variant holds its accuracy tolerance (status ``ok``)."""
    return r.get("status", "ok") == "ok" and is_timed(r)


def p50_of(r: dict | None, *, ok_only: bool = True) -> float | None:
    """The p50 of one bench result, where it was measured (``ok_only``: and the variant is ``ok``)."""
    if r is None:
        return None
    return r["p50_ms"] if (is_measured(r) if ok_only else is_timed(r)) else None


def _reference_accuracy(manifest: dict | None) -> float | None:
    if not manifest:
        return None
    for k in ("eval", "reference"):
        ref = manifest.get(k)
        if isinstance(ref, dict) and isinstance(ref.get("accuracy"), (int, float)):
            return float(ref["accuracy"])
    for a in records_of(manifest):
        r = a.retention
        if _number(r.accuracy) and _number(r.accuracy_delta):
            return float(r.accuracy) - float(r.accuracy_delta)
    return None


def collect_variants(merged: dict, manifests: dict[str, dict]) -> list[MeasuredVariant]:
    """Join bench results with manifest artifacts into one :class:`MeasuredVariant` per host and
    (preset, arch, runtime, precision); manifest artifacts that were never benchmarked still
    appear (their latency cells stay empty), so a failed export is visible."""
    variants: dict[tuple, MeasuredVariant] = {}
    hosts = list(merged["hosts"]) or ["unknown-host"]
    for r in merged["results"]:
        preset = r.get("preset") or _guess_preset(manifests, r["arch"])
        key = (r["host"], preset, r["arch"], r["runtime"], r["precision"])
        v = variants.get(key)
        if v is None:
            v = variants[key] = MeasuredVariant(host=r["host"], preset=preset, arch=r["arch"], runtime=r["runtime"],
                                        precision=r["precision"])
            v.latency_note = (r.get("latency_note")     # the bench's label: emulated host, off-target runtime
                              or host_latency_note(r["runtime"], merged["hosts"].get(r["host"])))
            _fill_from_manifest(v, manifests.get(f"{preset}/{r['arch']}"), r.get("artifact"))
        v.by_threads[int(r["threads"])] = r
        if r.get("weights"):
            if v.weights in ("unknown", "trained") or r["weights"] == "random-init":
                v.weights = r["weights"]
        for k in ("int8_mac_share", "accuracy", "accuracy_delta", "top1_agreement"):
            if getattr(v, k) is None and isinstance(r.get(k), (int, float)):
                setattr(v, k, float(r[k]))
        if v.bytes is None and isinstance(r.get("file_bytes"), int):
            v.bytes = r["file_bytes"]
        if v.retention is None and isinstance(r.get("retention"), dict):
            v.retention = dict(r["retention"])
        if isinstance(r.get("float_conv_unexpected"), int):   # the bench carries the export's census
            v.float_conv_unexpected = r["float_conv_unexpected"]
        if isinstance(r.get("execution_precision"), str):     # what the runtime said while timed
            v.execution_precision = r["execution_precision"]
        if r.get("status", "ok") != "ok" and v.status == "ok":
            v.status = r["status"]
            v.error = r.get("error")
    for mkey, m in manifests.items():
        for a in records_of(m):
            for h in hosts:
                key = (h, m["preset"], m["arch"], a.runtime, a.precision)
                if key not in variants:
                    v = variants[key] = MeasuredVariant(host=h, preset=m["preset"], arch=m["arch"],
                                                        runtime=a.runtime, precision=a.precision)
                    _fill_from_manifest(v, m, a.path)
    for v in variants.values():
        if v.int8_mac_share is None and v.precision == "fp32":
            v.int8_mac_share = 0.0
        if v.weights == "random-init":  # an untrained model's accuracy means nothing: never show one
            v.accuracy = v.accuracy_delta = None
            if v.retention is not None:
                v.retention = {k: v.retention.get(k) for k in RANDOM_SAFE if k in v.retention}
    return sorted(variants.values(), key=lambda v: v.sort_key)




def index(variants: list[MeasuredVariant]) -> dict[tuple, MeasuredVariant]:
    """``{(host, preset, arch, runtime, precision): MeasuredVariant}``."""
    return {(v.host, v.preset, v.arch, v.runtime, v.precision): v for v in variants}


def p50_at(idx: dict, host: str, preset: str, arch: str, runtime: str, precision: str, threads: int) -> float | None:
    """The p50 of one variant at one thread count, where it was measured successfully."""
    v = idx.get((host, preset, arch, runtime, precision))
    return p50_of(None if v is None else v.by_threads.get(threads))


def _guess_preset(manifests: dict, arch: str) -> str:
    presets = sorted({m["preset"] for m in manifests.values() if m["arch"] == arch})
    return presets[0] if len(presets) == 1 else "?"


def _fill_from_manifest(v: MeasuredVariant, manifest: dict | None, artifact_path) -> None:
    if manifest:
        v.weights = str(manifest.get("weights", v.weights))
    if v.runtime == "torch" and v.precision == "fp32":
        v.reference = True
        v.accuracy = _reference_accuracy(manifest)
        v.accuracy_delta = 0.0
        v.top1_agreement = 1.0
        v.int8_mac_share = 0.0
        return
    a = find_artifact(manifest, v.runtime, v.precision, artifact_path)
    if a is None:
        return
    v.status = a.status
    v.error = a.why_not_ok
    v.bytes = a.total_bytes if a.bytes is not None else v.bytes
    r = a.retention
    for k, x in (("int8_mac_share", a.int8_mac_share), ("accuracy", r.accuracy),
                 ("accuracy_delta", r.accuracy_delta), ("top1_agreement", r.top1_agreement)):
        if _number(x):
            setattr(v, k, float(x))
    if v.int8_mac_share is None and v.precision == "fp32":
        v.int8_mac_share = 0.0
    if r.stats is not None:
        v.retention = dict(r.stats)
    ov = a.extra("openvino")
    if isinstance(ov, dict) and isinstance(ov.get("execution_precision"), str):
        v.execution_precision = ov["execution_precision"]
    if isinstance(a.extra("int8_float_precision"), str):
        v.int8_float_precision = a.extra("int8_float_precision")
    census = a.extra("ort_optimized_census")
    if isinstance(census, dict) and isinstance(census.get("float_conv_unexpected"), int):
        v.float_conv_unexpected = census["float_conv_unexpected"]
    if isinstance(a.extra("compiled_for_threads"), int):
        v.compiled_for_threads = a.extra("compiled_for_threads")
    if isinstance(a.extra("cpu_isa"), str):
        v.cpu_isa = a.extra("cpu_isa")
    if _number(a.extra("compile_s")):
        v.compile_s = float(a.extra("compile_s"))


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def thread_counts(variants: list[MeasuredVariant], host: str | None = None) -> list[int]:
    return sorted({t for v in variants if host is None or v.host == host for t in v.by_threads})
