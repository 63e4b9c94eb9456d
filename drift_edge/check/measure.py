"""Measuring what a profile asks: its latency through ``run_bench`` (with the re-measurement
hook), its accuracy budgets through the deploy session on the export's held-out samples, and
which records describe a file the export no longer holds."""
from __future__ import annotations

from ..bench.schema import BenchRecord
from ..bench.stats import StopRule, get_mode
from ..errors import BadInput
from ..profiles import Profile
from .verdicts import records

def profile_rule(profile: Profile, quick: bool = False) -> tuple[str, StopRule, int]:
    m = profile.measure
    mode = "quick" if quick else m.get("mode", "default")
    rule, rounds = get_mode(mode)
    rule = rule.with_overrides(**{k: m.get(k) for k in ("warmup_runs", "warmup_s", "max_warmup_s", "min_runs",
                                                         "min_s", "max_s")})
    if not quick:
        rounds = m.get("rounds", rounds)
    return mode, rule, rounds


def measure_profile(profile: Profile, *, exports="exports", quick: bool = False, progress: bool = True,
                    pin: bool | None = None, spin: bool | None = None, rounds: int | None = None,
                    allow_code: bool = False):
    """Run what the profile asks through run_bench; returns ``(doc, remeasure)``."""
    from ..bench.discover import discover_variants
    from ..bench.runner import run_bench
    mode, rule, n_rounds = profile_rule(profile, quick)
    if rounds:
        n_rounds = rounds
    variants, skipped = discover_variants(exports, profile.preset, profile.archs, profile.runtimes,
                                          profile.precisions, allow_code=allow_code)
    variants = [v for v in variants if (v.runtime, v.precision) in profile.variants]
    m = profile.measure
    kw = dict(exports=exports, preset=profile.preset, archs=profile.archs, runtimes=profile.runtimes,
              precisions=profile.precisions, threads=profile.threads, batch=profile.batch, mode=mode, rule=rule,
              pin=m.get("pin", False) if pin is None else pin,
              spin=(m.get("spin", "on") == "on") if spin is None else spin, progress=progress,
              gemm_n=m.get("gemm_n", 1024), variants=variants, allow_code=allow_code)
    if "noisy_cv" in m:
        kw["noisy_cv"] = m["noisy_cv"]
    doc = run_bench(rounds=n_rounds, **kw)
    doc["settings"]["profile"] = profile.name
    if skipped:
        doc["skipped"] = skipped

    def remeasure(keys: set) -> dict:
        return run_bench(rounds=max(1, m.get("remeasure_rounds", 3)), select=keys, **kw)

    return doc, remeasure


def _manifest_path(exports, r: BenchRecord):
    from pathlib import Path
    return Path(exports) / str(r.preset) / str(r.arch) / "manifest.json"


def exports_at_hand(doc: dict, exports="exports") -> set[tuple]:
    """The ``(preset, arch)`` of a results file's records whose export is under ``exports``."""
    return {(r.preset, r.arch) for r in records(doc) if _manifest_path(exports, r).is_file()}


def stale_records(doc: dict, exports="exports") -> list[str]:
    """One line per record whose sha256 is not the one the export under ``exports`` now lists for
    that variant (the export changed after the measurement). Records of exports that are not at
    hand are not judged here."""
    from ..fileio import read_json_file
    out, manifests = [], {}
    for r in records(doc):
        key = (r.preset, r.arch)
        if key not in manifests:
            path = _manifest_path(exports, r)
            try:
                manifests[key] = read_json_file(path, "manifest") if path.is_file() else None
            except BadInput:
                manifests[key] = None
        m = manifests[key]
        if not isinstance(m, dict) or not r.sha256:
            continue
        if r.runtime == "torch":
            now = (m.get("checkpoint") or {}).get("sha256")
        else:
            now = next((a.get("sha256") for a in m.get("artifacts", [])
                        if (a.get("runtime"), a.get("precision")) == (r.runtime, r.precision)), None)
        if now and now != r.sha256:
            out.append(f"{r.arch} {r.runtime}:{r.precision} @{r.threads} was timed on sha256 "
                       f"{r.sha256[:12]}..., the export now holds {now[:12]}...")
    return out


def measure_accuracy(profile: Profile, doc: dict, exports="exports", *, log=None, allow_code: bool = False) -> dict:
    """For every (arch, variant) an accuracy budget of ``profile`` names on this host class,
    measure the retention through the deploy session on the export's held-out samples
    (:func:`drift_edge.heldout.measure_retention`; the fp32 reference and the samples once per
    export) and store it as ``retention_measured`` on the records of that variant. A variant
    whose export is not under ``exports`` is left unmeasured (its budget is then missing)."""
    from pathlib import Path

    from ..heldout import _logits, heldout_samples, measure_retention
    from ..hostinfo import host_class_of
    for r in doc.get("results", []):
        r.pop("retention_measured", None)
    cls = host_class_of(doc.get("host"))
    wanted: dict[str, list] = {}
    for b in profile.budgets:
        if b.kind == "accuracy" and b.holds_for(cls):
            for a in b.archs:
                wanted.setdefault(a, [])
                wanted[a] += [v for v in b.variants if v not in wanted[a]]
    for arch, variants in wanted.items():
        recs = {v: [r for r in doc.get("results", []) if BenchRecord.from_dict(r).key[:3] == (arch, *v)]
                for v in variants}     # the file's own entries: what check measures is stored on them
        path = Path(exports) / profile.preset / arch / "manifest.json"
        if not path.is_file() or not any(recs.values()):
            continue
        from ..artifacts import open_export
        from ..bench.worker import eager_classifier
        export = open_export(path)
        if export.manifest.get("weights") == "random-init":
            continue
        if log:
            log(f"measuring the held-out accuracy of {arch} ({', '.join(':'.join(v) for v in variants)}) through "
                "the deploy session")
        samples = heldout_samples(export.manifest)
        ref = _logits(eager_classifier(path, None), samples[0])
        for v, rs in recs.items():
            if not rs:
                continue
            m = measure_retention(path, *v, samples=samples, reference=ref, allow_code=allow_code,
                                  progress=log is not None)
            if log:
                log(f"  {arch} {':'.join(v)}: {len(samples[1])} held-out samples in {m['eval_seconds']:.1f} s "
                    f"({m['eval_ms_per_sample']:.2f} ms a sample)")
            for r in rs:
                r["retention_measured"] = m
    return doc
