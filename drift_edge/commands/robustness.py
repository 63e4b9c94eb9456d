"""``drift-edge robustness``: accuracy of every deployed variant under acquisition perturbations."""
from __future__ import annotations

import sys
from pathlib import Path

from ..data import MAX_N_SAMPLES
from ._common import add_arch, add_preset, add_trust_code, int_range

NAME = "robustness"
HELP = "accuracy of every exported variant (fp32, int8; TorchScript, ONNX Runtime) under perturbations"
DESCRIPTION = (
    "For every artifact in <exports>/<preset>/<arch>/manifest.json, accuracy on the held-out split "
    "under global gain x0.25..x2, per-band gain jitter, additive noise at 30/20/10 dB SNR, each band "
    "missing in turn and shadows; the same perturbed inputs for every variant. Prints a table per "
    "architecture, writes JSON (default reports/latest-robustness.json, plus a .md next to it) and a "
    "PNG plot, and reports robustness retention of each int8 variant against fp32 of the same runtime.")


def add_arguments(p):
    add_preset(p)
    p.add_argument("--exports", default="exports", help="export root holding <preset>/<arch>/manifest.json "
                                                        "(default: exports)")
    add_arch(p)
    p.add_argument("--data", default="synthetic", help="synthetic or a captures path (default: synthetic)")
    p.add_argument("--n-samples", type=int_range(1, MAX_N_SAMPLES), default=None,
                   help="evaluate an evenly spread subset of this many held-out samples (default: the whole "
                        "test split of the dataset the models were trained on)")
    p.add_argument("--seed", type=int, default=42, help="seed of the perturbation generators (default: 42)")
    p.add_argument("--json", metavar="PATH", default=None,
                   help="machine-readable results (default: reports/latest-robustness.json; a .md "
                        "table is written next to it)")
    p.add_argument("--plot", metavar="PATH", default=None,
                   help="PNG plot (default: next to the JSON, same name with .png)")
    add_trust_code(p)


def run(args) -> int:
    from ..errors import BadInput
    from ..fileio import atomic_write_bytes, atomic_write_json, atomic_write_text
    from ..models import resolve_archs
    from ..robustness import (
        DEFAULT_JSON,
        markdown,
        plot_png,
        random_init_warning,
        run_robustness,
    )

    if args.n_samples is not None and args.n_samples < 1:
        raise BadInput(f"--n-samples must be >= 1, got {args.n_samples}")
    archs = None if args.arch == "all" else resolve_archs(args.arch)
    report = run_robustness(args.preset, args.exports, archs, data=args.data, n_samples=args.n_samples,
                            seed=args.seed, allow_code=args.trust_code)
    warn = random_init_warning(report)
    if warn:
        print(f"\n{'!' * 78}\n{warn}\n{'!' * 78}\n", file=sys.stderr)
    md = markdown(report)
    print(md)
    jp = Path(args.json) if args.json else DEFAULT_JSON
    plot = Path(args.plot) if args.plot else jp.with_suffix(".png")
    atomic_write_bytes(plot, plot_png(report))
    atomic_write_text(jp.with_suffix(".md"), md + "\n")
    atomic_write_json(jp, report)
    print(f"wrote {jp}, {jp.with_suffix('.md')} and {plot}")
    if warn:
        print("(random-init weights: accuracies not meaningful)", file=sys.stderr)
    return 0
