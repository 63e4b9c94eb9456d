"""Child side of a profile: ``python -m drift_edge.profile.worker --spec JSON``.

In a fresh process, as the bench worker does (:mod:`drift_edge.bench.worker`): the thread
environment is set and the runtime imported before anything runs, the variant is loaded with
``drift_edge.runtime.load`` (containment, sha256, the deploy session) and its ``Classifier.predict``
is timed under the bench's stopping rule: that p50 is what ``bench`` would report here. Then the
same verified artifact is run through its backend's profiler (``backends/<runtime>/profile.py``,
``profile_artifact``), and its per-node times come back with the profiled runs' own wall times, so
the profiler's overhead and the per-node sum are stated against the p50 measured in the same
process. Prints one line ``@@DRIFT_EDGE_RESULT@@ {json}``.
"""
from __future__ import annotations

import importlib
import json
import os
import sys

from ..bench.rounds import RoundSpec, SessionInfo
from ..bench.worker import MARK, THREAD_ENV, import_runtime, load_variant, peak_rss_mb, pin_to, sample_input
from ..errors import BadInput


def profiler(runtime: str):
    """``profile_artifact`` of ``runtime``'s backend; None where the backend has no profiler."""
    from .. import catalog
    info = catalog.info(runtime)
    if info is None:
        raise BadInput(f"unknown runtime {runtime!r}")
    mod = importlib.import_module(info.module)
    fn = getattr(mod, "profile_artifact", None)
    if fn is None and info.builtin:
        try:
            fn = importlib.import_module(info.module.rsplit(".", 1)[0] + ".profile").profile_artifact
        except ModuleNotFoundError:
            return None
    return fn


def run(doc: dict) -> dict:
    """``doc``: ``{"round": RoundSpec.to_dict(), "runs": n, "warmup": k}`` (drift_edge.profile.run)."""
    from drift_edge.telemetry import disable_telemetry
    disable_telemetry()
    spec = RoundSpec.from_dict(doc.get("round") if isinstance(doc, dict) else None)
    threads = spec.threads
    for k in THREAD_ENV:
        os.environ[k] = str(threads)
    pinned = pin_to(threads) if spec.pin else None
    import numpy as np

    from drift_edge.bench.stats import measure
    rt = spec.runtime
    import_runtime(rt, threads)
    fn = profiler(rt)
    if fn is None:
        return {"ok": False, "skipped": True, "reason": f"the {rt} backend has no per-layer profiler"}
    x = sample_input(list(spec.input_shape), spec.seed)
    clf = load_variant(spec, threads)
    clf.predict(x)
    m = measure(lambda: clf.predict(x), spec.stop_rule())
    samples = [s * 1e3 for s in m["samples_s"]]
    prof = fn(clf.artifact, x, threads=threads, runs=int(doc["runs"]), warmup=int(doc.get("warmup", 3)),
              spin=spec.spin)
    return {"ok": True, "runtime": rt, "precision": spec.precision, "arch": spec.arch, "threads": threads,
            "pinned": pinned is not None, "sha256": clf.artifact.sha256, "artifact": str(clf.path),
            "bench_samples_ms": samples, "bench_p50_ms": float(np.median(samples)),
            "execution_precision": SessionInfo.of(clf.session.info).execution_precision,
            "peak_rss_mb": peak_rss_mb(), **prof}


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m drift_edge.profile.worker")
    p.add_argument("--spec", required=True, help="JSON spec (written by drift_edge.profile.run)")
    spec = json.loads(p.parse_args(argv).spec)
    try:
        res, code = run(spec), 0
    except Exception as e:  # noqa: BLE001 - reported to the parent as a failed profile
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        res, code = {"ok": False, "error": f"{type(e).__name__}: {msg}"[:500]}, 3
    sys.stdout.write(MARK + " " + json.dumps(res) + "\n")
    sys.stdout.flush()
    return code


if __name__ == "__main__":
    sys.exit(main())
