"""``drift-edge export``: TorchScript and ONNX artifacts (fp32, int8) with a manifest per architecture."""
from __future__ import annotations

import sys

from .. import catalog
from ..errors import BadInput, CheckFailed
from ..models import get_preset, resolve_archs
from ..records import ArtifactRecord
from ._common import add_arch, add_force, add_preset


def _records(m: dict) -> list[ArtifactRecord]:
    return [ArtifactRecord.from_dict(a) for a in m["artifacts"]]

NAME = "export"
HELP = "export TorchScript and ONNX artifacts (fp32 validated against PyTorch, int8) with a manifest"
DESCRIPTION = (
    "Export each architecture to <out>/<preset>/<arch>/: model.ts (torch.jit.trace + freeze; deprecated "
    "in torch 2.13 but supported), model.onnx (dynamo exporter, BatchNorm folded), int8 variants via "
    "drift_edge.quantize, model.safetensors and manifest.json. Every fp32 artifact is checked against "
    "eager PyTorch on held-out samples and edge cases at batch 1, 2 and 7; a disagreement exits 1 and "
    "leaves any previous export untouched. Without --checkpoint the checkpoints of `drift-edge train` "
    "are used (tiny/edge are trained on synthetic data first when missing).")


def add_arguments(p):
    add_preset(p)
    add_arch(p)
    p.add_argument("--checkpoint", nargs="+", metavar="PATH", default=None,
                   help="checkpoint(s), one per architecture in --arch order")
    p.add_argument("--out", default="exports", help="output root (default: exports)")
    p.add_argument("--formats", default=",".join(catalog.default_formats()),
                   help="torchscript,onnx,openvino,pt2,executorch (default: torchscript,onnx,openvino; openvino is "
                        "converted from the onnx; pt2, an AOTInductor package compiled for this CPU, needs a C++ "
                        "compiler and about half a minute per model; executorch, a .pte for Arm (XNNPACK), needs "
                        "the executorch extra)")
    p.add_argument("--opset", type=int, default=None,
                   help="ONNX opset (default: 20, torch 2.13's dynamo default)")
    p.add_argument("--quantize", default="dynamic,static",
                   help="int8 variants: dynamic,static or none (default: dynamic,static)")
    p.add_argument("--random-init", action="store_true",
                   help="export untrained weights (latency work only; marked in the manifest)")
    p.add_argument("--data", default="synthetic",
                   help="held-out/calibration data: synthetic or a PATH (default: synthetic)")
    p.add_argument("--checkpoints-root", default="checkpoints",
                   help="where `drift-edge train` wrote checkpoints (default: checkpoints)")
    p.add_argument("--ort-activation", choices=("auto", "uint8", "int8"), default="auto",
                   help="ONNX Runtime static int8 activation type: auto measures U8S8 against S8S8 on this host "
                        "and keeps the faster (default: auto)")
    p.add_argument("--quiet", action="store_true", help="only the summary table")
    add_force(p)


def run(args) -> int:
    from ..export import export_arch, parse_formats, parse_quantize

    get_preset(args.preset)
    archs = resolve_archs(args.arch)
    parse_formats(args.formats)
    parse_quantize(args.quantize)
    if args.opset is not None and not 7 <= args.opset <= 23:
        raise BadInput(f"--opset {args.opset} is out of range (7-23)")
    if args.checkpoint and len(args.checkpoint) != len(archs):
        raise BadInput(f"--checkpoint got {len(args.checkpoint)} path(s) for {len(archs)} architecture(s) "
                       f"({', '.join(archs)}); give one per architecture")
    if args.checkpoint and args.random_init:
        raise BadInput("--checkpoint and --random-init are mutually exclusive")
    from pathlib import Path

    from ..fileio import check_output_dir
    for arch in archs:   # every output folder is acceptable before the first export starts
        check_output_dir(Path(args.out) / args.preset / arch, force=args.force, flag="--out")
    if args.random_init:
        print("!" * 78 + "\n!! RANDOM-INIT: exporting UNTRAINED weights (latency-only work). Predictions are\n"
              "!! meaningless; every manifest says weights='random-init'.\n" + "!" * 78, file=sys.stderr)
    from ..export.options import TRAINABLE_PRESETS
    if not args.checkpoint and not args.random_init and args.preset in TRAINABLE_PRESETS and len(archs) > 1:
        from ..pretrain import ensure_checkpoints   # missing checkpoints trained side by side, before any timing
        ensure_checkpoints(args.preset, archs, root=args.checkpoints_root, data=args.data)
    manifests, failed = [], []
    for i, arch in enumerate(archs):
        print(f"{arch} ({args.preset}):")
        try:
            m = export_arch(arch, args.preset, args.out, checkpoint=args.checkpoint[i] if args.checkpoint else None,
                            formats=args.formats, quantize=args.quantize, random_init=args.random_init,
                            opset=args.opset, data=args.data, progress=not args.quiet,
                            checkpoints_root=args.checkpoints_root, force=args.force,
                            ort_activation=args.ort_activation)
            manifests.append(m)
        except CheckFailed as e:
            failed.append((arch, str(e)))
            print(f"{arch}: FAILED validation; previous export (if any) left untouched", file=sys.stderr)
    _summary(manifests)
    if any(r.runtime == "torchscript" for m in manifests for r in _records(m)):
        print("note: torch.jit.trace/freeze/save are deprecated in torch 2.13 but supported; the warnings are "
              "recorded in each manifest (artifacts[].deprecations)")
    weak = [f"{m['arch']}/{r.path} {r.precision} ({r.status})" for m in manifests for r in _records(m)
            if r.status not in ("ok", "skipped")]
    skipped = [f"{m['arch']} {r.runtime}:{r.precision} ({r.reason or 'skipped'})" for m in manifests
               for r in _records(m) if r.status == "skipped"]
    if skipped:
        print(f"note: {len(skipped)} variant(s) skipped: this host cannot build or run them: {'; '.join(skipped)}")
    if weak:
        print(f"note: {len(weak)} int8 variant(s) did not pass (kept, marked in the manifest, not loaded by "
              f"drift_edge.runtime by default): {', '.join(weak)}")
    if any(m["weights"] == "random-init" for m in manifests):
        print("WARNING: these exports hold RANDOM-INIT weights (manifest weights='random-init')", file=sys.stderr)
    if failed:
        raise CheckFailed("\n".join(msg for _, msg in failed))
    return 0


def _summary(manifests) -> None:
    if not manifests:
        return
    hdr = (f"{'arch':<14} {'artifact':<24} {'runtime':<12} {'precision':<13} {'status':<18} {'bytes':>10} "
           f"{'max_abs':>9} {'max_rel':>9} {'top1':>6} {'acc':>6}  exporter")
    print(hdr)
    print("-" * len(hdr))
    for m in manifests:
        for r in _records(m):
            par = r.parity
            acc, top1 = r.retention.accuracy, r.retention.top1_agreement
            exp = r.extra("exporter") or ""
            if r.extra("fallback_reason"):
                exp += f" (fallback: {r.extra('fallback_reason')[:60]})"
            if r.extra("opset"):
                exp += f" opset {r.extra('opset')}"
            print(f"{m['arch']:<14} {r.path:<24} {r.runtime:<12} {r.precision:<13} {r.status:<18} "
                  f"{r.total_bytes:>10,} {_g(par and par.max_abs):>9} {_g(par and par.max_rel):>9} "
                  f"{'-' if top1 is None else f'{top1:.3f}':>6} {'-' if acc is None else f'{acc:.3f}':>6}  {exp}")
    for m in manifests:
        e = m["eval"]
        acc = "accuracy null (random-init)" if e.get("accuracy") is None else \
            f"fp32 accuracy {e['accuracy']:.3f}, F1 {e['f1']:.3f}"
        print(f"{m['arch']}: weights {m['weights']}, {acc} on {e.get('n_samples')} {e.get('data')} "
              f"{e.get('split') or ''} samples")


def _g(v) -> str:
    return "-" if v is None else f"{v:.1e}"
