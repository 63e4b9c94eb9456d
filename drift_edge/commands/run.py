"""``drift-edge run``: the main job end to end: train (where no checkpoint exists), export
every architecture to TorchScript, ONNX and OpenVINO with int8 variants, benchmark, robustness,
a latency study at deployable size (edge DRIFT, random-init, latency only; tiny preset), and the
report. ``--preset edge`` is the trained study at the size that deploys: four trained edge
models, and every number of its report on them. An interrupted run resumes: finished
checkpoints are used and complete exports of them kept (:mod:`drift_edge.resume`)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ..errors import BadInput
from ..records import ArtifactRecord
from ._common import add_arch, add_force, add_preset, add_recipe, int_range, non_negative_float, positive_float

NAME = "run"
STUDY_RESULTS = "latest-latency-study.json"
#: the lock file a run holds in its export root and reports root while it runs (drift_edge.fileio.try_lock)
RUN_LOCK = ".drift-edge-run.lock"
#: int8 modes per preset unless --quantize: at edge size ONNX Runtime's dynamic int8 (ConvInteger)
#: runs 5-6x slower than fp32 and PyTorch's quantises only the head (docs/export-and-int8.md, "Int8 quantisation"), so the edge
#: study builds static int8 only; ask for dynamic with --quantize dynamic,static
DEFAULT_QUANTIZE = {"edge": "static"}
#: held-out samples of the robustness study per preset unless --robustness-samples: 18 perturbed
#: copies of each go through every variant (edge DRIFT: about 25 ms a sample and variant on 2 cores;
#: 64 samples took 7:03 of a 46-minute edge run on the AVX2 EPYC, so the edge study takes 32: 576
#: paired predictions per variant against its fp32, accuracies per perturbation +-17 pts)
ROBUSTNESS_SAMPLES = {"edge": 32}
HELP = "the whole pipeline: train if needed, export + int8, bench, robustness, deployment report"
DESCRIPTION = (HELP[0].upper() + HELP[1:] + ". Library notices known to be harmless here (torchao's optional "
               "kernels, two torch 2.13 deprecations raised inside torch and torchao, NNCF and ONNX Runtime "
               "calibration progress) are not printed: "
               "one line at the end counts them, and DRIFT_EDGE_SHOW_LIBRARY_NOISE=1 shows them. Every other "
               "warning and error is printed as it comes.")


def add_arguments(p):
    add_preset(p)
    add_arch(p)
    p.add_argument("--threads", default=None,
                   help="bench thread counts (default: 2 where $CI is set, else 1,2)")
    p.add_argument("--exports", default="exports", help="export root (default: exports)")
    p.add_argument("--reports", default="reports", help="reports root (default: reports)")
    p.add_argument("--checkpoints-root", default="checkpoints",
                   help="where train writes / export looks for checkpoints (default: checkpoints)")
    p.add_argument("--data", default="synthetic", help="synthetic or a captures path (default: synthetic)")
    p.add_argument("--quantize", default=None,
                   help="int8 modes, or none (default: dynamic,static; static for the edge preset)")
    add_recipe(p)
    p.add_argument("--fresh", action="store_true",
                   help="export again even where a complete export of the same checkpoint is there (default: an "
                        "interrupted run keeps its finished checkpoints and exports)")
    p.add_argument("--profiles", default=None,
                   help="profiles the report also recommends for (default: ci-tiny for the tiny preset)")
    p.add_argument("--latency-budget-ms", type=positive_float, default=100.0,
                   help="p50 target of the report's recommendation (default: 100 ms, 10 images/s)")
    p.add_argument("--accuracy-tolerance", type=non_negative_float, default=1.0,
                   help="largest accuracy drop against fp32, in points (default: 1.0)")
    p.add_argument("--random-init", action="store_true",
                   help="latency-only run on untrained weights (said loudly in every output)")
    p.add_argument("--robustness-samples", type=int_range(1, 1_000_000), default=None,
                   help="held-out samples for the robustness study, evenly spread over the held-out side "
                        "(default: 256, 32 for edge; `drift-edge robustness` alone uses the whole side)")
    p.add_argument("--latency-study", default=None, metavar="PRESET:ARCH[,ARCH]|none",
                   help="also export and bench these at deployable size with RANDOM-INIT weights, labelled "
                        "latency-only (default: edge:drift when --preset is tiny, else none)")
    p.add_argument("--thorough", action="store_true", help="longer benchmark (default: quick)")
    add_force(p)


def validate(args) -> dict:
    """Every flag of ``run``, checked before the first export writes anything: returns the parsed
    values (archs, threads, profiles). Refuses (BadInput) bad names, thresholds, sample counts,
    unreadable profiles, a missing --data path, a paper checkpoint that is not there, and output
    folders or files that could not be written or that drift-edge would not replace."""
    import math

    from ..bench.plan import parse_threads
    from ..export import parse_quantize
    from ..fileio import check_output_dir, check_output_file
    from ..models import get_preset, resolve_archs
    from ..report.constraints import resolve_profiles

    get_preset(args.preset)
    archs = resolve_archs(args.arch)
    threads = parse_threads(args.threads) if args.threads is not None else None
    if args.quantize is None:
        args.quantize = DEFAULT_QUANTIZE.get(args.preset, "dynamic,static")
    if args.robustness_samples is None:
        args.robustness_samples = ROBUSTNESS_SAMPLES.get(args.preset, 256)
    parse_quantize(args.quantize)
    if not (math.isfinite(args.latency_budget_ms) and args.latency_budget_ms > 0):
        raise BadInput(f"--latency-budget-ms must be a finite number > 0, got {args.latency_budget_ms}")
    if not (math.isfinite(args.accuracy_tolerance) and args.accuracy_tolerance >= 0):
        raise BadInput(f"--accuracy-tolerance must be a finite number >= 0, got {args.accuracy_tolerance}")
    if args.robustness_samples < 1:
        raise BadInput(f"--robustness-samples must be >= 1, got {args.robustness_samples}")
    if args.data != "synthetic" and not Path(args.data).exists():
        raise BadInput(f"--data {args.data} does not exist (use 'synthetic' or a captures path)")
    study = _latency_study(args)
    names = args.profiles if args.profiles is not None else ("ci-tiny" if args.preset == "tiny" else "")
    profiles = [s.strip() for s in names.split(",") if s.strip()]
    target = f"run: p50 <= {args.latency_budget_ms:g} ms, drop <= {args.accuracy_tolerance:g} pts"
    profiles += [{"profile": target, "latency_budget_ms": args.latency_budget_ms,
                  "accuracy_tolerance_pts": args.accuracy_tolerance, "arch": a, "preset": args.preset}
                 for a in archs]
    resolve_profiles(profiles, presets=[args.preset] + ([study[0]] if study else []))  # every profile loads
    if not args.random_init:
        from ..export.options import TRAINABLE_PRESETS
        from ..train import default_checkpoint_path
        for a in archs:
            ck = Path(default_checkpoint_path(args.preset, a, args.checkpoints_root))
            if ck.is_file():
                continue
            if args.preset not in TRAINABLE_PRESETS:
                raise BadInput(f"no checkpoint for {args.preset}/{a} at {ck}; run `drift-edge train --preset "
                               f"{args.preset} --arch {a}` first, or pass --random-init for latency-only work")
            check_output_file(ck, flag="--checkpoints-root")
    for a in archs:
        check_output_dir(Path(args.exports) / args.preset / a, force=args.force, flag="--exports")
    if study:
        for a in study[1]:
            check_output_dir(Path(args.exports) / study[0] / a, force=args.force, flag="--exports")
    reports = Path(args.reports)
    for f in ("latest-bench.json", "latest-robustness.json", STUDY_RESULTS):
        check_output_file(reports / f, flag="--reports")
    check_output_dir(reports / f"{args.preset}-latest", force=args.force, flag="--reports")
    if args.recipe is not None and not args.random_init:
        _check_recipe_of_checkpoints(args, archs)
    return {"archs": archs, "threads": threads, "profiles": profiles, "study": study}


def _check_recipe_of_checkpoints(args, archs) -> None:
    """An explicit --recipe must not be answered with a checkpoint trained by another."""
    from ..checkpoint import read_checkpoint
    from ..train import default_checkpoint_path, recipe_name_of
    for a in archs:
        ck = Path(default_checkpoint_path(args.preset, a, args.checkpoints_root))
        if not ck.is_file():
            continue
        name = recipe_name_of(read_checkpoint(ck)[1].get("train_info"))
        if name != args.recipe:
            raise BadInput(f"{ck} was trained with the {name} recipe, not --recipe {args.recipe}; move it away "
                           f"(or pass another --checkpoints-root) to train it again")


def _latency_study(args) -> tuple[str, list[str]] | None:
    """``(preset, archs)`` of the latency study, or None."""
    from ..models import get_preset, resolve_archs
    text = args.latency_study if args.latency_study is not None else ("edge:drift" if args.preset == "tiny" else "none")
    if text.strip().lower() == "none":
        return None
    preset, sep, archs = text.partition(":")
    if not sep or not archs.strip():
        raise BadInput(f"--latency-study {text!r}: give PRESET:ARCH[,ARCH] (e.g. edge:drift) or none")
    get_preset(preset.strip())
    if preset.strip() == args.preset:
        raise BadInput(f"--latency-study {text!r}: the study is at another size than --preset {args.preset}")
    return preset.strip(), resolve_archs(archs.strip())


class _Stages:
    """``[run k/N mm:ss]`` before each stage: where a long run is, and how long it has taken."""

    def __init__(self, total: int):
        self.total, self.k, self.t0 = total, 0, time.perf_counter()

    def __call__(self, what: str) -> None:
        self.k += 1
        s = int(time.perf_counter() - self.t0)
        print(f"[run {self.k}/{self.total} {s // 60:02d}:{s % 60:02d}] {what}", flush=True)


def run(args) -> int:
    """The pipeline (:func:`_run`), with the library notices known to be harmless hidden and
    explained in one line at the end (:class:`drift_edge.warninglines.LibraryNoise`)."""
    from ..warninglines import LibraryNoise
    noise = LibraryNoise()
    try:
        with noise:
            return _run(args)
    finally:
        line = noise.summary()
        if line:
            print(line, file=sys.stderr, flush=True)


def _run(args) -> int:
    v = validate(args)
    locks = _lock_outputs(args)      # after validation (a refused run makes no folder), before any work
    try:
        return _pipeline(args, v)
    finally:
        for f in locks:
            f.close()


def _lock_outputs(args) -> list:
    """The run lock (:data:`RUN_LOCK`, :func:`drift_edge.fileio.try_lock`) of the export root and
    of the reports root: two runs writing the same exports or reports would time each other and
    replace each other's files, so the second is refused (BadInput) before it writes anything.
    Roots whose lock file exists are tried first, so a run refused there creates no other one."""
    import os

    from ..fileio import try_lock
    roots = {}
    for root in (args.exports, args.reports):
        roots.setdefault(os.path.realpath(root), Path(root))
    held = []
    for root in sorted(roots.values(), key=lambda r: not (r / RUN_LOCK).exists()):
        f, holder = try_lock(root / RUN_LOCK)
        if f is None:
            for g in held:
                g.close()
            who = f"pid {holder}" if holder and holder.isdigit() else "another process"
            raise BadInput(f"another `drift-edge run` ({who}) is writing {root}/; wait until it ends, or give this "
                           f"run other --exports and --reports folders")
        held.append(f)
    return held


def _pipeline(args, v: dict) -> int:
    from ..artifacts import open_export
    from ..bench.runner import format_table, run_bench, save_results
    from ..export import export_arch, parse_formats, parse_quantize
    from ..export.options import DEFAULT_FORMATS
    from ..report import build_report
    from ..resume import reusable_export
    from ..train import default_checkpoint_path

    archs, threads, profiles, study = v["archs"], v["threads"], v["profiles"], v["study"]
    t0 = time.perf_counter()
    stage = _Stages((0 if args.random_init else 1) + len(archs) + 3 + (2 if study else 0))
    if not args.random_init:      # validate() made sure every missing checkpoint can be trained
        from ..pretrain import ensure_checkpoints
        stage(f"checkpoints ({args.preset})")
        ensure_checkpoints(args.preset, archs, root=args.checkpoints_root, data=args.data, recipe=args.recipe)
    failed, skipped, kept = [], [], []
    formats, modes = parse_formats(DEFAULT_FORMATS), parse_quantize(args.quantize)
    for arch in archs:
        folder = Path(args.exports) / args.preset / arch
        keep, why = (False, "") if args.random_init or args.fresh else reusable_export(
            folder, default_checkpoint_path(args.preset, arch, args.checkpoints_root), formats, modes)
        if keep:
            stage(f"export {arch} ({args.preset}): kept {folder} ({why}; --fresh exports again)")
            manifest = open_export(folder).manifest
            kept.append(arch)
        else:
            stage(f"export {arch} ({args.preset})")
            manifest = export_arch(arch, args.preset, args.exports, quantize=args.quantize,
                                   random_init=args.random_init, data=args.data,
                                   checkpoints_root=args.checkpoints_root, force=args.force)
        records = [ArtifactRecord.from_dict(a) for a in manifest["artifacts"]]
        failed += [f"{arch} {a.runtime}:{a.precision} ({a.status})" for a in records if a.status not in ("ok", "skipped")]
        skipped += [(args.preset, arch, a.runtime, a.precision, a.why_not_ok) for a in records
                    if a.status == "skipped"]
    stage("bench")
    # Code-bearing artifacts load unsigned only where every export was made by this run (a home
    # without a writable key signs nothing); a kept export's code was verified as signed here,
    # so then every one is, and nothing unsigned is allowed to run.
    made_now = not kept
    doc = run_bench(exports=args.exports, preset=args.preset, archs=archs, threads=threads,
                    mode="thorough" if args.thorough else "quick", allow_code=made_now,
                    progress=sys.stderr.isatty())   # a bar redrawn in place is noise in a log
    print(format_table(doc))
    paths = save_results(doc, None, args.reports)
    results = [p for p in paths if "latest" not in str(p)][:1] or paths[:1]
    stage(f"robustness ({args.robustness_samples} held-out samples)")
    from ..fileio import atomic_write_json
    from ..robustness import run_robustness
    rob = run_robustness(args.preset, args.exports, archs, data=args.data, n_samples=args.robustness_samples,
                         progress=False, allow_code=made_now)
    rob_path = atomic_write_json(f"{args.reports}/latest-robustness.json", rob)
    if study:
        results.append(_run_study(args, study, threads, stage, skipped))
    stage("report")
    out = build_report([str(r) for r in results[:1] + results[1:]], args.exports, args.reports,
                       name=f"{args.preset}-latest", profiles=profiles, robustness=rob_path, force=args.force)
    if skipped:
        from ..console import skipped_lines
        print("skipped, not failed (this host cannot build or run them):\n"
              + "\n".join(f"  {line}" for line in skipped_lines(skipped)), file=sys.stderr)
    if failed:
        print("variants that did not pass their check (kept, marked in the manifest and report): "
              + "; ".join(failed), file=sys.stderr)
    if args.random_init:
        print("RANDOM-INIT WEIGHTS: latencies only; no accuracy figure in this run means anything",
              file=sys.stderr)
    print(f"done in {time.perf_counter() - t0:.0f} s. Open the report: {out / 'index.html'} "
          f"(markdown: {out / 'report.md'})")
    return 0


def _run_study(args, study: tuple[str, list[str]], threads, stage, skipped: list) -> Path:
    """Export the study's architectures with RANDOM-INIT weights (fp32 + int8-static, TorchScript,
    ONNX Runtime, OpenVINO) and bench them: what int8 buys at a size where it matters. Latency
    only: every manifest, record and the report say random-init. Variants this host cannot build
    are appended to ``skipped`` as ``(preset, arch, runtime, precision, reason)``."""
    from ..bench.runner import format_table, run_bench, save_results
    from ..export import export_arch
    from ..export.options import DEFAULT_FORMATS
    preset, archs = study
    stage(f"latency study: export {', '.join(archs)} ({preset}, RANDOM-INIT weights, latency only)")
    for arch in archs:
        manifest = export_arch(arch, preset, args.exports, quantize="static", random_init=True, data=args.data,
                               formats=DEFAULT_FORMATS, force=args.force, progress=False)
        skipped += [(preset, arch, a.runtime, a.precision, a.why_not_ok)
                    for a in map(ArtifactRecord.from_dict, manifest["artifacts"]) if a.status == "skipped"]
    stage(f"latency study: bench {preset} ({', '.join(archs)})")
    doc = run_bench(exports=args.exports, preset=preset, archs=archs, threads=threads, mode="quick",
                    precisions=["fp32", "bf16", "int8-static"], allow_code=True,   # made by this run
                    progress=sys.stderr.isatty())
    print(format_table(doc))
    (path,) = save_results(doc, Path(args.reports) / STUDY_RESULTS, None)   # latest-bench.json stays the main bench
    print(f"wrote {path}")
    return path
