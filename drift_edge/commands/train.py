"""``drift-edge train``: the paper's recipe over seeds, a Table-I-shaped summary and checkpoints."""
from __future__ import annotations

from ..errors import BadInput
from ..data import MAX_N_SAMPLES
from ..train import RECIPE_BOUNDS
from ._common import add_arch, add_json, add_preset, add_recipe, float_range, int_range


def _bounded(key):
    lo, hi, lo_open, integer = RECIPE_BOUNDS[key]
    return int_range(lo, hi) if integer else float_range(lo, hi, lo_open=lo_open)

NAME = "train"
HELP = "train architectures with the paper's recipe over seeds; print accuracy/F1 mean +- std (Table I)"


def add_arguments(p):
    add_preset(p)
    add_arch(p)
    p.add_argument("--seeds", default="42,7,21", help="comma-separated training seeds (default: 42,7,21)")
    p.add_argument("--data", default="synthetic",
                   help="'synthetic' (acquisition-model scenes for the preset's sensor) or a captures path: "
                        "root/<class>/<sequence>/ folder, CSV or .npz (default: synthetic)")
    p.add_argument("--out", default="checkpoints",
                   help="checkpoint root: <out>/<preset>/<arch>.safetensors (first seed) and "
                        "<arch>.seed<S>.safetensors (default: checkpoints)")
    add_json(p)
    add_recipe(p)
    p.add_argument("--epochs", type=_bounded("epochs"), default=None, help="epoch budget (default: 20, the paper's and the plateau recipe's at edge)")
    p.add_argument("--lr", type=_bounded("lr"), default=None,
                   help="learning rate in (0, 1] (default: the paper's 1e-4; 3e-3 for the tiny preset, where 1e-4 "
                        "is measured not to train)")
    p.add_argument("--batch-size", type=_bounded("batch_size"), default=None, help="batch size (default: 16)")
    p.add_argument("--contrastive-lambda", type=_bounded("contrastive_lambda"), default=None,
                   help="weight of the contrastive term on GAP(F_delta), DRIFT only (default: 0)")
    p.add_argument("--margin", type=_bounded("margin"), default=None, help="contrastive margin m (default: 1.0)")
    p.add_argument("--n-samples", type=int_range(1, MAX_N_SAMPLES), default=None,
                   help="synthetic data: training-side samples (default per preset: tiny 768, edge 384, "
                        "paper 160); for captures, ignored")
    p.add_argument("--n-val", type=int_range(0, MAX_N_SAMPLES), default=None,
                   help="synthetic data: validation samples generated from sessions of their own (default per "
                        "preset: edge 288; tiny and paper 0); 0 carves validation from the training side by "
                        "sequence (80/20); for captures, ignored")
    p.add_argument("--n-test", type=int_range(1, MAX_N_SAMPLES), default=None,
                   help="synthetic data: held-out samples, generated from other sessions than the training side "
                        "(default per preset: tiny 2016, edge 2016, paper 96)")
    p.add_argument("--difficulty", choices=("hard", "easy"), default="hard",
                   help="synthetic scenes: hard (default; colour nuisances that do not cancel in ratios, "
                        "misregistration, glints, thin sheens) or easy (the old scenes, solved by one ratio)")
    p.add_argument("--augment", choices=("preset", "on", "off"), default="preset",
                   help="flips, 90-degree turns and per-band gain jitter on training batches (default: preset: "
                        "on for edge and paper, off for tiny)")
    p.add_argument("--sensor", default=None,
                   help="override the preset's sensor (rededge-p: oil-on-soil, nir-10: water-on-grass)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars or epoch lines")


def _seeds(text: str) -> list[int]:
    from ..experiments import check_seeds
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise BadInput(f"--seeds must be comma-separated integers, got {text!r}") from None
    return check_seeds(seeds)


def run(args) -> int:
    from ..experiments import seed_checkpoint_path, seed_sweep
    from ..fileio import atomic_write_json, check_output_file
    from ..models import PUBLISHED, get_preset, resolve_archs
    from ..train import TrainData, default_checkpoint_path, dist_info, recipe_for

    get_preset(args.preset)
    archs = resolve_archs(args.arch)
    seeds = _seeds(args.seeds)
    data = TrainData(args.data, args.n_samples, n_test=args.n_test, difficulty=args.difficulty, n_val=args.n_val)
    overrides = {}
    if args.sensor:
        from ..bands import get_sensor
        overrides["sensor"] = get_sensor(args.sensor).name
    settings = {k: getattr(args, k) for k in ("epochs", "lr", "batch_size", "contrastive_lambda", "margin")}
    if args.augment != "preset":
        from ..data.augment import DEFAULT_AUGMENT, NO_AUGMENT
        settings["augment"] = DEFAULT_AUGMENT if args.augment == "on" else NO_AUGMENT
    recipes = {a: recipe_for(a, args.preset, args.recipe, **settings) for a in archs}   # bad settings: exit 2 before any work
    for arch in archs:                                                       # every output writable before training
        check_output_file(default_checkpoint_path(args.preset, arch, args.out), flag="--out")
        for seed in seeds:
            check_output_file(seed_checkpoint_path(args.out, args.preset, arch, seed), flag="--out")
    if args.json:
        check_output_file(args.json)
    world, rank = dist_info()
    try:
        sweep = seed_sweep(args.preset, archs=archs, seeds=seeds, recipes=recipes, data=data,
                           model_overrides=overrides, checkpoints=args.out, progress=not args.no_progress)
    finally:
        if world > 1:
            import torch.distributed as dist
            if dist.is_initialized():
                dist.barrier()
                dist.destroy_process_group()
    if rank != 0:
        return 0
    rows = [_row(s, sweep, args, PUBLISHED) for s in sweep.summaries()]
    info = sweep.train_info
    _print_table(rows, args, info, len(seeds))
    if args.json:
        atomic_write_json(args.json, {
            "schema_version": 1, "preset": args.preset, "data": args.data, "source": info["source"],
            "seeds": seeds, "world_size": world,
            "split": info["split"], "n_samples": info["n_samples"], "n_train": info["n_train"],
            "n_val": info["n_val"], "n_test": info["n_test"],
            "std": "sample standard deviation over seeds (ddof=1; 0 for one seed)",
            "results": rows,
            "published": {"note": "paper Table I, real oil-on-soil data (MicaSense RedEdge-P), paper-size models",
                          "accuracy_pct": PUBLISHED["accuracy_pct"], "f1": PUBLISHED["f1"]}})
        print(f"wrote {args.json}")
    return 0


def _row(s, sweep, args, published) -> dict:
    from ..train import default_checkpoint_path
    per_seed = [{"seed": r.seed, "accuracy": r.accuracy, "f1": r.f1, "epochs_run": r.epochs_run,
                 "seconds_per_epoch": r.seconds_per_epoch, "checkpoint": r.checkpoint}
                for r in sweep.runs if r.arch == s.arch]
    return {"arch": s.arch, "accuracy_pct_mean": 100 * s.accuracy_mean, "accuracy_pct_std": 100 * s.accuracy_std,
            "f1_mean": s.f1_mean, "f1_std": s.f1_std, "seconds_per_epoch": s.seconds_per_epoch,
            "epochs_run": list(s.epochs_run), "per_seed": per_seed,
            "checkpoint": str(default_checkpoint_path(args.preset, s.arch, args.out)),
            "published_accuracy_pct": published["accuracy_pct"].get(s.arch),
            "published_f1": published["f1"].get(s.arch)}


def _print_table(rows, args, info, n_seeds):
    from ..mdtable import console
    print(f"preset {args.preset}, data {info['source']}: {info['n_train']} train / {info['n_val']} val / "
          f"{info['n_test']} test samples, sequence-level split; mean +- std over {n_seeds} seed(s)")
    body = []
    for r in rows:
        pa, pf = r["published_accuracy_pct"], r["published_f1"]
        body.append([r["arch"], f"{r['accuracy_pct_mean']:.2f} +- {r['accuracy_pct_std']:.2f}",
                     f"{r['f1_mean']:.3f} +- {r['f1_std']:.3f}", f"{r['seconds_per_epoch']:.2f}",
                     ",".join(map(str, r["epochs_run"])),
                     f"{pa[0]:.2f} +- {pa[1]:.2f}" if pa else "-", f"{pf[0]:.3f} +- {pf[1]:.2f}" if pf else "-"])
    print(console(["arch", "accuracy (%)", "F1", "s/epoch", "epochs", "published acc (%)", "published F1"],
                  body, align="lrrrrrr"))
    print("published: paper Table I on the real oil-on-soil data with paper-size models; "
          "the rows above are this run's data and preset.")
