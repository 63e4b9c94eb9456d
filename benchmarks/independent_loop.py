"""Cross-check of `drift-edge bench`: its predict p50 against an independent timing loop.

For each (variant, thread count), in alternating pairs: one `drift_edge.bench.run_bench` round
(a fresh worker through runtime.load + Classifier.predict, its stop rule and statistics), then a
fresh Python process that knows nothing of the bench code: thread variables set before start,
`drift_edge.runtime.load(manifest, runtime=, precision=, threads=)`, warm-up, then
`time.perf_counter()` around each of N `predict` calls, median. The bench is trusted when the two
medians (over the pairs) agree within --tolerance (default 10 %).

    python benchmarks/independent_loop.py --exports exports --preset edge --arch drift \
        --variants onnxruntime:fp32,onnxruntime:int8-static,openvino:int8-static --threads 1,2

A benchmark, not a test: it prints a table and writes --json; exit 1 when a ratio is outside the
tolerance.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from statistics import median

LOOP = r"""
import sys; del sys.path[0]          # nothing from the working directory (python -c puts it first)
import json, os, time
import numpy as np
from drift_edge.runtime import load
manifest, runtime, precision, threads, n, warm = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
clf = load(manifest, runtime=runtime, precision=precision, threads=threads)
x = np.random.default_rng(1).uniform(0.0, 0.6, size=(1, clf.n_bands, *clf.size)).astype(np.float32)
for _ in range(warm):
    clf.predict(x)
t = []
for _ in range(n):
    t0 = time.perf_counter()
    clf.predict(x)
    t.append((time.perf_counter() - t0) * 1e3)
print(json.dumps({"p50_ms": float(np.median(t)), "n": n}))
"""

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def loop_p50(manifest: str, runtime: str, precision: str, threads: int, n: int, warm: int) -> float:
    env = {**os.environ, **{k: str(threads) for k in THREAD_VARS}}
    out = subprocess.run([sys.executable, "-c", LOOP, manifest, runtime, precision, str(threads), str(n), str(warm)],
                         env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["p50_ms"]


def bench_p50(exports: str, preset: str, arch: str, runtime: str, precision: str, threads: int) -> float:
    from drift_edge.bench import run_bench
    doc = run_bench(exports=exports, preset=preset, archs=[arch], runtimes=[runtime], precisions=[precision],
                    threads=[threads], rounds=1, gemm=False, progress=False,
                    select={(arch, runtime, precision, threads)}, log=lambda *a, **k: None)
    (rec,) = doc["results"]
    if rec.get("status") == "failed-bench":
        raise RuntimeError(f"bench failed: {rec.get('error')}")
    return rec["p50_ms"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--exports", default="exports")
    p.add_argument("--preset", default="edge")
    p.add_argument("--arch", default="drift")
    p.add_argument("--variants", default="onnxruntime:fp32,onnxruntime:int8-static,openvino:int8-static")
    p.add_argument("--threads", default="1,2")
    p.add_argument("--pairs", type=int, default=3, help="alternating bench/loop pairs per cell (default 3)")
    p.add_argument("--runs", type=int, default=200, help="timed predict calls per loop process (default 200)")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--tolerance", type=float, default=0.10)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    from drift_edge.telemetry import disable_telemetry
    disable_telemetry()
    manifest = os.path.join(a.exports, a.preset, a.arch, "manifest.json")
    variants = [v.strip().split(":") for v in a.variants.split(",") if v.strip()]
    try:
        threads = [int(s) for s in a.threads.split(",")]
    except ValueError:
        threads = []
    problems = [f"no manifest at {manifest} (export it first: drift-edge export --preset {a.preset})"
                if not os.path.isfile(manifest) else None,
                "--variants must be runtime:precision[,...]" if not variants or any(len(v) != 2 for v in variants)
                else None,
                "--threads must be positive integers, e.g. 1,2" if not threads or min(threads) < 1 else None,
                "--pairs, --runs and --warmup must be >= 1" if min(a.pairs, a.runs, a.warmup) < 1 else None]
    problems = [x for x in problems if x]
    if problems:   # bad input: one line, exit 2, before any measurement
        print(f"independent_loop: error: {problems[0]}", file=sys.stderr)
        return 2
    rows = []
    for runtime, precision in variants:
        v = f"{runtime}:{precision}"
        for t in threads:
            b, lp = [], []
            for _ in range(a.pairs):
                b.append(bench_p50(a.exports, a.preset, a.arch, runtime, precision, t))
                lp.append(loop_p50(manifest, runtime, precision, t, a.runs, a.warmup))
            rows.append({"variant": v, "threads": t, "bench_p50_ms": median(b), "loop_p50_ms": median(lp),
                         "ratio": median(b) / median(lp), "bench_pairs_ms": b, "loop_pairs_ms": lp})
            r = rows[-1]
            print(f"{v:28s} {t:2d}T  bench {r['bench_p50_ms']:8.3f} ms  loop {r['loop_p50_ms']:8.3f} ms  "
                  f"ratio {r['ratio']:.3f}", flush=True)
    bad = [r for r in rows if abs(r["ratio"] - 1) > a.tolerance]
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"arch": a.arch, "preset": a.preset, "tolerance": a.tolerance, "rows": rows}, f, indent=1)
    print(f"{len(rows) - len(bad)} of {len(rows)} within +-{a.tolerance:.0%}")
    return 1 if bad else 0


if __name__ == "__main__":
    from drift_edge.errors import BadInput
    try:
        sys.exit(main())
    except BadInput as e:   # e.g. a variant the export does not have: one line, exit 2
        print(f"independent_loop: error: {e}", file=sys.stderr)
        sys.exit(2)
