"""Child side of a measurement: ``python -m drift_edge.bench.worker --spec JSON``.

Sets the thread environment and (optionally) CPU affinity *before* the runtime is imported, then
times what deploys: ``drift_edge.runtime.load(manifest, runtime, precision, threads)`` (the
manifest lookup, containment and sha256 verification included) and ``Classifier.predict``; then
steady state: ``predict`` under the stopping rule (the headline), then the bare ``session.run``
the same way, so the wrapper's overhead (input checks, copy, softmax, arg-max) is a measured
number. Prints one line ``@@DRIFT_EDGE_RESULT@@ {json}`` on stdout.

How the start-up figures are measured (one fresh process per (variant, thread count)):

- ``import_ms``: importing what a deploying process imports before it calls ``load``: the deploy
  loader (``drift_edge.runtime``, numpy with it) and the artifact's runtime library
  (``onnxruntime``, ``openvino``, or ``torch`` with its thread counts set), nothing else.
- ``load_ms``: the ``drift_edge.runtime.load(...)`` call alone, in that process: what it imports
  lazily (the backend's session module), reads, hashes, checks and compiles.
- ``first_ms``: the first ``predict``; ``cold_start_ms = load_ms + first_ms`` is the deploy
  loader's cold start, the runtime already imported (a robot pays ``import_ms`` once more).

Before the timer the worker imports only its own small modules (errors, telemetry, catalog,
rounds) and the standard library. The ONNX Runtime path imports neither torch nor onnx (nor
openvino, nncf, fvcore, matplotlib; onnx only for a manifest too old to record the file's
external data), the OpenVINO path openvino and no torch (``tests/test_worker_imports.py``). Run
as a script it leaves with ``os._exit`` once its line is flushed: the interpreter's teardown
(torch's takes most of a second) measures nothing and would only slow the bench.

Test/diagnostic hook: ``DRIFT_EDGE_INJECT_DELAY_MS="arch:runtime:precision=ms[,...]"`` (``*``
matches any field) adds a sleep of ``ms`` to every timed call of the matching variant, so that a
real slowdown can be injected end to end (``drift-edge check`` must then fail). Never set it for
real measurements; records carry ``injected_delay_ms`` when it applied.
"""
from __future__ import annotations

import importlib
import json
import os
import sys
import time
from pathlib import Path
from types import MappingProxyType

from ..errors import BadInput
from .rounds import Round, RoundSpec, SessionInfo

MARK = "@@DRIFT_EDGE_RESULT@@"
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
INJECT_ENV = "DRIFT_EDGE_INJECT_DELAY_MS"


def parse_inject(value: str | None) -> list[tuple[str, str, str, float]]:
    """``"drift:onnxruntime:int8-static=5,*:torch:fp32=1"`` -> [(arch, runtime, precision, ms)]."""
    out = []
    for part in (value or "").replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        key, sep, ms = part.partition("=")
        fields = key.split(":")
        if not sep or len(fields) != 3:
            raise BadInput(f"{INJECT_ENV}: expected arch:runtime:precision=ms, got {part!r}")
        try:
            delay = float(ms)
        except ValueError:
            raise BadInput(f"{INJECT_ENV}: delay {ms!r} is not a number in ms") from None
        if delay < 0:
            raise BadInput(f"{INJECT_ENV}: delay must be >= 0, got {delay}")
        out.append((fields[0].strip(), fields[1].strip(), fields[2].strip(), delay))
    return out


def injected_delay_ms(arch: str, runtime: str, precision: str, value: str | None = None) -> float:
    value = os.environ.get(INJECT_ENV) if value is None else value
    total = 0.0
    for a, r, p, ms in parse_inject(value):
        if a in ("*", arch) and r in ("*", runtime) and p in ("*", precision):
            total += ms
    return total


def pin_to(threads: int) -> list[int] | None:
    """Restrict this process to the first ``threads`` usable cores (all of them if fewer)."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return None
    chosen = cpus[:max(1, threads)]
    os.sched_setaffinity(0, chosen)
    return chosen


def peak_rss_mb() -> float | None:
    """Peak resident set of this process image. On Linux VmHWM of /proc/self/status: unlike
    ``ru_maxrss`` it is not inherited across fork+exec from the (torch-loaded) parent."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource
    except ImportError:  # Windows
        return None
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024 * 1024) if sys.platform == "darwin" else rss / 1024


def sample_input(shape, seed: int):
    import numpy as np
    rng = np.random.default_rng(seed)
    # reflectance-scaled (DN / 65535); typical scene reflectances sit well below 1
    return rng.uniform(0.0, 0.6, size=shape).astype(np.float32)


def _random_eager(arch: str, preset: str, seed: int, threads: int):
    """Eager PyTorch fp32 with untrained weights (``--random-init``): no export, nothing verified."""
    import torch

    from drift_edge.artifacts import Artifact
    from drift_edge.backends.torch_eager.session import module_session
    from drift_edge.models import create_model
    from drift_edge.runtime import Classifier
    torch.manual_seed(seed)
    model = create_model(arch, preset).eval()
    cfg = model.config
    meta = {"input": {"name": "bands", "shape": ["N", cfg.n_bands, *cfg.input_size]},
            "class_names": list(cfg.class_names),
            "normalization": {"band_mean": cfg.band_mean, "band_std": cfg.band_std}}
    art = Artifact(path=Path("<random-init>"), runtime="torch", precision="fp32", verified=False)
    return Classifier(art, module_session(model, threads), meta)


def eager_classifier(manifest, threads: int | None):
    """Eager PyTorch fp32 (the reference) of an export, behind the same ``Classifier.predict`` as an
    artifact: the checkpoint is contained and sha256-verified through the export's manifest, and
    opened by the torch backend (:mod:`drift_edge.backends.torch_eager.session`)."""
    from drift_edge.artifacts import Artifact, open_export
    from drift_edge.backends.torch_eager.session import open_artifact
    from drift_edge.runtime import Classifier
    export = open_export(str(manifest))
    ck = export.checkpoint()
    m = export.manifest
    meta = {"input": m["input"], "class_names": m["class_names"], "normalization": m.get("normalization")}
    art = Artifact(path=ck, runtime="torch", precision="fp32", verified=True, export=export,
                   sha256=m["checkpoint"]["sha256"])
    return Classifier(art, open_artifact(art, threads), meta)


def load_variant(spec: RoundSpec, threads: int):
    """What a robot runs: ``runtime.load`` (manifest lookup, containment, sha256 of the bytes that
    are loaded, the backend session of :mod:`drift_edge.backends`); eager torch through its
    verified checkpoint (or untrained, ``spec.random_init``)."""
    if spec.runtime == "torch":
        if spec.random_init:
            return _random_eager(spec.arch, spec.preset, spec.seed, threads)
        return eager_classifier(spec.manifest, threads)
    from drift_edge.runtime import load
    return load(spec.manifest, runtime=spec.runtime, precision=spec.precision, threads=threads,
                allow_failed=True, spin=spec.spin, allow_code=spec.allow_code)


def torch_threads(threads: int) -> None:
    import torch
    torch.set_num_threads(threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set (cannot happen in a fresh process)
        pass


def import_runtime(rt: str, threads: int) -> float:
    """Import what a process that deploys ``rt`` imports before ``load``: the deploy loader
    (``drift_edge.runtime``) and ``rt``'s runtime (torch with its thread counts set, before
    anything runs); the seconds it took."""
    t0 = time.perf_counter()
    from drift_edge import catalog
    backend = catalog.info(rt)
    if backend is None:
        raise BadInput(f"unknown runtime {rt!r}")
    import drift_edge.runtime  # noqa: F401 - the deploy loader (numpy, artifacts, backends registry)
    if backend.torch_threads:
        import torch  # noqa: F401
        torch_threads(threads)
    elif rt == "onnxruntime":
        import onnxruntime  # noqa: F401
    elif rt == "openvino":
        import openvino  # noqa: F401
    else:                 # a plugin: its backend module imports its runtime (timed as the import)
        importlib.import_module(backend.module)
    return time.perf_counter() - t0


def run(spec: RoundSpec) -> Round:
    """Time ``spec`` in this process (module docstring): the round this worker prints."""
    from drift_edge.telemetry import disable_telemetry
    disable_telemetry()   # before any runtime import: ONNX Runtime, OpenVINO and NNCF send nothing
    threads = spec.threads
    for k in THREAD_ENV:  # the parent sets these too; make sure before any runtime import
        os.environ[k] = str(threads)
    affinity = pin_to(threads) if spec.pin else None
    delay_ms = injected_delay_ms(spec.arch, spec.runtime, spec.precision)
    import_s = import_runtime(spec.runtime, threads)   # numpy comes with the deploy loader, so it counts here
    import numpy as np

    from drift_edge.bench.stats import measure

    rule = spec.stop_rule()
    x = sample_input(list(spec.input_shape), spec.seed)
    # cold start: load (verification included) + first predict, as a robot starting up pays it
    t0 = time.perf_counter()
    clf = load_variant(spec, threads)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    clf.predict(x)
    first_s = time.perf_counter() - t0
    bare = clf.session.run

    def predict():
        out = clf.predict(x)
        if delay_ms:
            time.sleep(delay_ms / 1e3)
        return out

    def call():
        out = bare(x)
        if delay_ms:
            time.sleep(delay_ms / 1e3)
        return out

    m = measure(predict, rule)        # the headline: what deploys
    mb = measure(call, rule)          # the bare runtime call
    out = np.asarray(bare(x), np.float32)
    mw = measure(lambda: clf.wrapper_only(x, out), rule.with_overrides(warmup_s=0.0, min_s=0.05, max_s=0.5))
    try:
        aff_now = sorted(os.sched_getaffinity(0))
    except AttributeError:
        aff_now = None
    session = SessionInfo.of(clf.session.info)     # read after it ran: some runtimes read their pool back in a call

    def ms(samples_s):
        return tuple(s * 1e3 for s in samples_s)
    return Round(
        ok=True, arch=spec.arch, runtime=spec.runtime, precision=spec.precision,
        threads_requested=threads, threads_in_force=session.threads_in_force,
        interop_threads=session.interop_threads, execution_precision=session.execution_precision,
        verified=clf.verified, artifact=str(clf.path),
        # the bytes this process loaded (verified against the manifest it read): the parent refuses a
        # round whose file is not the one it discovered (an export replaced during the bench)
        sha256=clf.artifact.sha256, weights=(clf.manifest or {}).get("weights"),
        import_ms=import_s * 1e3, load_ms=load_s * 1e3, first_ms=first_s * 1e3,
        cold_start_ms=(load_s + first_s) * 1e3,
        samples_ms=ms(m["samples_s"]), bare_samples_ms=ms(mb["samples_s"]), wrapper_samples_ms=ms(mw["samples_s"]),
        warmup_runs=m["warmup_runs"], stopped_by=m["stopped_by"], peak_rss_mb=peak_rss_mb(),
        injected_delay_ms=delay_ms or None,
        info=MappingProxyType({**session.reported, "affinity": aff_now, "pinned": affinity is not None,
                               "env": {k: os.environ.get(k) for k in THREAD_ENV}, "pid": os.getpid()}))


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m drift_edge.bench.worker")
    p.add_argument("--spec", required=True, help="JSON measurement spec (written by the bench runner)")
    args = p.parse_args(argv)
    try:
        res = run(RoundSpec.from_dict(json.loads(args.spec)))
        code = 0 if res.ok else 3
    except Exception as e:  # noqa: BLE001 - reported to the parent as a failed record
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        res = Round.failed(f"{type(e).__name__}: {msg}"[:500], peak_rss_mb=peak_rss_mb())
        code = 3
    sys.stdout.write(MARK + " " + json.dumps(res.to_dict()) + "\n")
    sys.stdout.flush()
    return code


if __name__ == "__main__":
    _code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_code)    # the result is out: skip the interpreter's teardown (module docstring)
