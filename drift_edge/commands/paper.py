"""``drift-edge paper``: the paper's protocol (Table I and the computational figures)."""
from __future__ import annotations

from ..data import MAX_N_SAMPLES
from ._common import add_arch, add_json, add_preset, add_recipe, check_study_outputs, int_range, write_study

NAME = "paper"
HELP = "the paper's protocol: four architectures x seeds 42, 7, 21 -> Table I and computational table"
DESCRIPTION = (
    "Trains every architecture with every seed (the preset's recipe per architecture; runs side by "
    "side, one per core; each written to a seed checkpoint, a finished one read back) and writes "
    "Table I (test accuracy and F1, mean +- std over seeds) and the computational table (params, "
    "fvcore GFLOPs, measured eager fp32 latency at 1 thread) next to the published figures, as "
    "markdown and JSON under --out.")


def add_arguments(p):
    add_preset(p)
    p.add_argument("--data", default="synthetic", help="synthetic or a captures path (default: synthetic)")
    p.add_argument("--seeds", default="42,7,21", help="comma-separated seeds (default: 42,7,21)")
    add_recipe(p)
    p.add_argument("--epochs", type=int_range(1, 10_000), default=None, help="epoch budget (default: the recipe's)")
    p.add_argument("--n-samples", type=int_range(1, MAX_N_SAMPLES), default=None,
                   help="synthetic dataset size before the split (default per preset)")
    add_arch(p)
    p.add_argument("--difficulty", choices=("hard", "easy"), default="hard",
                   help="synthetic scenes: hard (default) or easy (the old scenes, solved by one band ratio)")
    p.add_argument("--latency-runs", type=int_range(1, 10_000), default=7,
                   help="timed forward passes per architecture, median reported (default: 7)")
    p.add_argument("--checkpoints-root", default="checkpoints",
                   help="each run is written to <root>/<preset>/<arch>.seed<S>.safetensors, and a finished one "
                        "(the same recipe, seed and data; for the first seed also the default checkpoint "
                        "drift-edge run trained) is read back instead of trained again (default: checkpoints)")
    p.add_argument("--jobs", type=int_range(1, 256), default=None,
                   help="runs trained at once, in separate processes sharing the cores (default: one per core)")
    add_json(p)
    p.add_argument("--out", default=None, help="output folder (default: reports/paper-<preset>/)")


def run(args) -> int:
    from ..experiments import paper_markdown, paper_protocol
    from ..models import get_preset, resolve_archs
    from ..train import TrainData
    from .train import _seeds

    get_preset(args.preset)
    seeds = _seeds(args.seeds)
    archs = resolve_archs(args.arch)
    TrainData(args.data, args.n_samples, difficulty=args.difficulty)   # a missing path: exit 2 before any work
    out = args.out or f"reports/paper-{args.preset}"
    check_study_outputs(out, "paper", args.json)
    from ..experiments import seed_checkpoint_path
    from ..fileio import check_output_file
    from ..hostinfo import core_counts
    for a in archs:                                                     # every checkpoint writable before training
        for s in seeds:
            check_output_file(seed_checkpoint_path(args.checkpoints_root, args.preset, a, s), flag="--checkpoints-root")
    jobs = args.jobs if args.jobs is not None else core_counts()["cores_usable"]
    report = paper_protocol(args.preset, data=args.data, seeds=seeds, epochs=args.epochs,
                            archs=archs, n_samples=args.n_samples, difficulty=args.difficulty,
                            latency_runs=args.latency_runs, recipe=args.recipe,
                            checkpoints=args.checkpoints_root, jobs=jobs)
    write_study(out, "paper", report, paper_markdown(report), args.json)
    return 0
