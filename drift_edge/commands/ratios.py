"""``drift-edge ratios``: the single band-ratio experiment (paper Table II)."""
from __future__ import annotations

from ..data import MAX_N_SAMPLES
from ._common import add_json, add_preset, check_study_outputs, int_range, write_study

NAME = "ratios"
HELP = "single band-ratio study (paper Table II): one ratio-only classifier per ordered band pair"
DESCRIPTION = (
    "Trains a ratio-only classifier on each single ordered band ratio B_p/B_q (all B(B-1) pairs, 30 for "
    "six bands) with the baseline recipe, and writes the test accuracies in the paper's Table II layout "
    "(3-column grid, 1-based band numbers, the paper's pair order) next to the published values "
    "(real oil-on-soil data) as markdown and JSON.")


def add_arguments(p):
    add_preset(p)
    p.add_argument("--data", default="synthetic", help="synthetic or a captures path (default: synthetic)")
    p.add_argument("--seed", type=int, default=42, help="training seed (default: 42)")
    p.add_argument("--epochs", type=int_range(1, 10_000), default=None,
                   help="epochs per pair (default: 6 on tiny, the recipe's 20 otherwise)")
    p.add_argument("--n-samples", type=int_range(1, MAX_N_SAMPLES), default=None,
                   help="synthetic dataset size before the split (default per preset)")
    p.add_argument("--pairs", default=None,
                   help="only these pairs, 1-based as in the paper, e.g. B5/B3,B5/B1 (default: all)")
    add_json(p)
    p.add_argument("--out", default=None, help="output folder (default: reports/ratios-<preset>/)")


def _parse_pairs(text, n_bands):
    from ..bands import validate_pairs
    from ..errors import BadInput
    pairs = []
    for item in text.split(","):
        bits = item.strip().upper().replace("B", "").split("/")
        if len(bits) != 2 or not all(b.isdigit() for b in bits):
            raise BadInput(f"bad pair {item!r}; write 1-based pairs like B5/B3")
        pairs.append((int(bits[0]) - 1, int(bits[1]) - 1))
    try:
        return validate_pairs(pairs, n_bands)
    except ValueError as e:
        raise BadInput(str(e)) from None


def run(args) -> int:
    from ..bands import get_sensor
    from ..errors import BadInput
    from ..experiments import ratio_experiment, ratio_markdown
    from ..models import get_preset

    if args.epochs is not None and args.epochs < 1:
        raise BadInput(f"--epochs must be >= 1, got {args.epochs}")
    if args.n_samples is not None and args.n_samples < 1:
        raise BadInput(f"--n-samples must be >= 1, got {args.n_samples}")
    n_bands = get_sensor(get_preset(args.preset)["sensor"]).n_bands
    pairs = _parse_pairs(args.pairs, n_bands) if args.pairs else None
    out = args.out or f"reports/ratios-{args.preset}"
    check_study_outputs(out, "ratios", args.json)
    report = ratio_experiment(args.preset, data=args.data, seed=args.seed, epochs=args.epochs,
                              n_samples=args.n_samples, pairs=pairs)
    md = ratio_markdown(report)
    write_study(out, "ratios", report, md, args.json)
    return 0
