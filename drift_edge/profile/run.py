"""Parent side of ``drift-edge profile``: find the deployed variants, profile each (artifact, thread
count) in a fresh process (:mod:`.worker`), map its nodes to the model's layers, line fp32 and int8
up per runtime, add the host's peaks and ONNX Runtime's per-layer SQNR, and return the document
(schema in docs/interfaces.md). A profile is a separate run from ``bench``: nothing it measures
enters a bench result."""
from __future__ import annotations

import datetime as _dt
import sys

import numpy as np

from .. import catalog
from ..errors import BadInput

SCHEMA_VERSION = 1
KIND = "drift-edge-profile"
#: runtimes with a per-layer profiler (the others are listed as skipped with the reason their
#: backend gives, drift_edge.catalog.BackendInfo.not_profiled)
PROFILED = catalog.profiled_runtimes()
MAX_RUNS = 1000
SQNR_SAMPLES = 16
#: a layer group counts towards the host's best rate only with this much compute time (ms): less is noise
MIN_PEAK_MS = 1.0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _onnx_of(export, precision: str):
    """The verified ONNX graph of ``export`` at ``precision`` (None where it has none)."""
    import onnx
    for rec in export.records:
        if rec.runtime == "onnxruntime" and rec.precision == precision and rec.has_file:
            data = export.verify(rec).read_verified()
            return data, onnx.load_from_string(data)
    return None


def layer_map(export):
    """The export's layer map: from its fp32 ONNX graph and its int8-static one (whose node
    names ONNX Runtime keeps), and the fp32 graph's tensors in graph order."""
    from .layers import LayerMap
    graphs = {p: g for p in ("fp32", "int8-static") if (g := _onnx_of(export, p))}
    lm = LayerMap.from_onnx(*[g[1] for g in graphs.values()])
    import torch

    from ..models import model_from_config
    from .layers import eager_compute_order
    model = model_from_config(export.manifest["config"]).eval()
    lm.order = eager_compute_order(model, torch.zeros(1, *export.input_shape))
    first = next(iter(graphs.values()), None)
    order = [o for n in first[1].graph.node for o in n.output] if first else []
    return lm, order, graphs


def calibration_samples(manifest: dict, n: int) -> np.ndarray:
    """``n`` samples of the training side of the export's data (where calibration draws from)."""
    from ..heldout import export_split
    synthetic = ((manifest.get("eval") or {}).get("data") or "synthetic") == "synthetic"
    x, _, _ = export_split(manifest, "train", n_samples=None if synthetic else max(n, 64))
    pick = np.unique(np.linspace(0, len(x) - 1, min(n, len(x))).round().astype(int))
    return np.ascontiguousarray(x[pick], np.float32)


def census_check(profile: dict, record) -> dict | None:
    """The int8 export's census of float compute layers against the layers this profile saw run in
    float: ``agree`` when they are the same set."""
    if record is None or profile["precision"] == "fp32":
        return None
    if profile["runtime"] in ("onnxruntime", "torchscript"):
        census = record.extra("float_island_modules")
    else:
        census = record.extra("float_layers")
    if census is None:
        return None
    seen = sorted({r["path"] or r["name"] for r in profile["rows"] if r["kind"] == "compute"
                   and r["exec_precision"] != "int8"})
    census = sorted({str(c) for c in census})
    return {"census": census, "profile": seen, "agree": census == seen}


def measure_sqnr(profiles: list[dict], variants, maps: dict, log) -> dict:
    """Per ``arch/runtime`` with an int8-static profile: the per-layer SQNR of its int8 activations
    against fp32 on :data:`SQNR_SAMPLES` calibration samples (:mod:`.sqnr`), or the reason it is
    missing (``error``); the times stand without it."""
    from ..errors import reason_line
    from . import sqnr as sq
    out = {}
    for arch, rt in sorted({(p["arch"], p["runtime"]) for p in profiles if p["precision"] == "int8-static"}):
        lm, order, graphs = maps[arch]
        v = next(v for v in variants if v.arch == arch)
        key = f"{arch}/{rt}"
        try:
            x = calibration_samples(v.manifest, SQNR_SAMPLES)
            if rt == "onnxruntime" and "fp32" in graphs and "int8-static" in graphs:
                out[key] = sq.ort_layer_sqnr(graphs["fp32"][0], graphs["int8-static"][0], x, lm, order)
            elif rt in sq.NOT_MEASURED:
                out[key] = {"error": sq.NOT_MEASURED[rt], "layers": {}}
        except Exception as e:  # noqa: BLE001 - the times stand without it; say why it is missing
            out[key] = {"error": reason_line(e), "layers": {}}
            log(f"warning: {key}: per-layer SQNR not measured ({reason_line(e)})")
    return out


def effective_peaks(gemm: dict | None, profiles: list[dict]) -> dict | None:
    """Per precision the best rate this host reached in this run: the GEMM calibration's peak, or
    a layer group of a profile at the same thread count where that is faster (a vendor convolution
    kernel can beat the GEMM the calibration found), with its source."""
    from .compare import gflops_per_s
    if gemm is None:
        return None
    out = {k: {**v, "source": f"GEMM calibration ({v.get('kernel')})"} for k, v in gemm.items()
           if isinstance(v, dict) and v.get("gflops_per_s")}
    for p in profiles:
        prec = "int8" if p["precision"].startswith("int8") else p["precision"]
        for name, g in p["groups"].items():
            if not g["macs"] or g["compute_ms"] < MIN_PEAK_MS or any(k != prec for k in g["precisions"]):
                continue
            rate = gflops_per_s(g["macs"], g["compute_ms"])
            if rate > out.get(prec, {}).get("gflops_per_s", 0):
                out[prec] = {"gflops_per_s": rate, "source": f"{p['runtime']} {p['precision']} {name} (profiled)"}
    return out


def run_profile(*, exports="exports", preset="tiny", archs="all", runtimes=None, precisions=None, threads=(1,),
                runs: int = 30, warmup: int = 3, pin: bool = False, peaks: bool = True, sqnr: bool = True,
                progress: bool = True, allow_code: bool = False, log=_log) -> dict:
    from ..artifacts import open_export
    from ..bench import child
    from ..bench.peaks import gemm_peaks
    from ..bench.plan import parse_choice, parse_threads, runnable
    from ..bench.rounds import RoundSpec
    from ..bench.schema import PRECISIONS
    from ..bench.stats import get_mode
    from ..catalog import artifact_runtimes, host_latency_note
    from ..deployed import deployed_variants
    from ..hostinfo import host_info
    from ..models import get_preset, resolve_archs
    from .aggregate import profile_record
    from .compare import across, compare

    get_preset(preset)
    arch_list = resolve_archs(archs)
    rt_list = parse_choice(runtimes, artifact_runtimes(), "--runtime")
    pr_list = parse_choice(precisions, PRECISIONS, "--precision")
    thr = parse_threads(threads)
    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
        raise BadInput(f"--runs must be an integer in 1..{MAX_RUNS}, got {runs!r}")
    variants, skipped = deployed_variants(exports, preset, arch_list, runtimes=rt_list, precisions=pr_list,
                                          allow_code=allow_code)
    if not variants:
        raise BadInput(f"no artifact under {exports}/{preset} matches --runtime {','.join(rt_list)} "
                       f"--precision {','.join(pr_list)}")
    rule, _ = get_mode("default")
    host = host_info()
    maps = {}
    profiles, failed = [], []
    todo = [(v, t) for t in thr for v in variants]
    named = set() if runtimes is None or rt_list == list(artifact_runtimes()) else set(rt_list)   # --runtime names
    todo, skipped = runnable(todo, skipped, named=named, log=log, verb="profile")   # before any worker starts
    from tqdm import tqdm
    bar = tqdm(total=len(todo), desc=f"profile {preset}", unit="variant", file=sys.stderr,
               disable=not progress, leave=False)
    try:
        for v, t in todo:
            bar.set_postfix_str(f"{v.arch} {v.runtime}:{v.precision} @{t}")
            if v.runtime not in PROFILED:
                skipped.append({"arch": v.arch, "runtime": v.runtime, "precision": v.precision, "threads": t,
                                "status": "skipped", "reason": catalog.not_profiled_reason(v.runtime) or
                                f"no per-layer profiler for {v.runtime} (profiled: {', '.join(PROFILED)})"})
                bar.update(1)
                continue
            if v.arch not in maps:
                maps[v.arch] = layer_map(open_export(v.manifest_path))
            spec = {"round": RoundSpec(runtime=v.runtime, precision=v.precision, arch=v.arch, preset=v.preset,
                                       threads=t, manifest=str(v.manifest_path), input_shape=(1, *v.input_shape),
                                       rule=rule.to_dict(), pin=pin, allow_code=allow_code).to_dict(),
                    "runs": runs, "warmup": warmup}
            res = child.run_child("drift_edge.profile.worker", spec, t, timeout=600)
            bar.update(1)
            if not res.get("ok"):
                row = {"arch": v.arch, "runtime": v.runtime, "precision": v.precision, "threads": t}
                if res.get("skipped"):
                    skipped.append({**row, "status": "skipped", "reason": res.get("reason")})
                else:
                    failed.append({**row, "status": "failed-profile", "error": res.get("error")})
                continue
            if res.get("sha256") != v.sha256:
                failed.append({"arch": v.arch, "runtime": v.runtime, "precision": v.precision, "threads": t,
                               "status": "failed-profile", "error": "the artifact changed during the profile"})
                continue
            p = profile_record(res, maps[v.arch][0])
            p["weights"], p["preset"] = v.weights, preset
            p["census_check"] = census_check(p, v.record)
            p["latency_note"] = host_latency_note(v.runtime, host)
            profiles.append(p)
    finally:
        bar.close()
    peak = {}
    if peaks:
        for t in sorted({p["threads"] for p in profiles}):
            res = gemm_peaks(t, pin=pin)
            peak[t] = res.get("peaks") if res.get("ok") else None
            if not res.get("ok"):
                log(f"warning: GEMM peaks at {t} thread(s) not measured ({res.get('error')}); no peak analysis")
    sqnrs = measure_sqnr(profiles, variants, maps, log) if sqnr else {}
    comparisons = []
    peak = {t: effective_peaks(peak.get(t), [p for p in profiles if p["threads"] == t]) for t in peak}
    for p in profiles:
        if p["precision"] == "fp32":
            continue
        base = next((q for q in profiles if q["precision"] == "fp32" and
                     (q["arch"], q["runtime"], q["threads"]) == (p["arch"], p["runtime"], p["threads"])), None)
        if base is not None:
            s = sqnrs.get(f"{p['arch']}/{p['runtime']}") if p["precision"] == "int8-static" else None
            comparisons.append(compare(base, p, peak.get(p["threads"]), s))
    return {"schema_version": SCHEMA_VERSION, "kind": KIND, "host": host,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "settings": {"exports": str(exports), "preset": preset, "archs": arch_list, "runtimes": rt_list,
                         "precisions": pr_list, "threads": thr, "runs": runs, "warmup": warmup, "pin": pin,
                         "bench_rule": rule.to_dict(), "sqnr_samples": SQNR_SAMPLES if sqnr else 0},
            "peaks": {str(k): v for k, v in peak.items()}, "profiles": profiles, "comparisons": comparisons,
            "across": across(profiles, peak),
            "sqnr": sqnrs, "skipped": skipped, "failed": failed,
            "note": "a separate run from bench: profiling adds overhead (profiler_overhead per profile), and "
                    "no number here enters a bench result"}
