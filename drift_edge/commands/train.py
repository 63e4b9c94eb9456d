"""``drift-edge train``: the paper's recipe over seeds, a Table-I-shaped summary and checkpoints."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import BadInput
from ..data import MAX_N_SAMPLES
from ..train import RECIPE_BOUNDS
from ._common import add_arch, add_json, add_preset, float_range, int_range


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
    p.add_argument("--epochs", type=_bounded("epochs"), default=None, help="epoch budget (default: 20, the paper's)")
    p.add_argument("--lr", type=_bounded("lr"), default=None,
                   help="learning rate in (0, 1] (default: the paper's 1e-4; 3e-3 for the tiny preset, where 1e-4 "
                        "is measured not to train)")
    p.add_argument("--batch-size", type=_bounded("batch_size"), default=None, help="batch size (default: 16)")
    p.add_argument("--contrastive-lambda", type=_bounded("contrastive_lambda"), default=None,
                   help="weight of the contrastive term on GAP(F_delta), DRIFT only (default: 0)")
    p.add_argument("--margin", type=_bounded("margin"), default=None, help="contrastive margin m (default: 1.0)")
    p.add_argument("--n-samples", type=int_range(1, MAX_N_SAMPLES), default=None,
                   help="synthetic dataset size before the split (default per preset: tiny 960, edge 480, "
                        "paper 160); for captures, ignored")
    p.add_argument("--sensor", default=None,
                   help="override the preset's sensor (rededge-p: oil-on-soil, nir-10: water-on-grass)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars or epoch lines")


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise BadInput(f"--seeds must be comma-separated integers, got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise BadInput(f"--seeds needs distinct integers, got {text!r}")
    return seeds


def _mean_std(v: list[float]) -> tuple[float, float]:
    a = np.asarray(v, dtype=float)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def run(args) -> int:
    from ..errors import BadInput
    from ..fileio import atomic_write_json, check_output_file
    from ..models import PUBLISHED, get_preset, resolve_archs
    from ..train import (
        default_checkpoint_path,
        dist_info,
        prepare,
        recipe_for,
        train_model,
    )

    get_preset(args.preset)
    archs = resolve_archs(args.arch)
    seeds = _seeds(args.seeds)
    if args.n_samples is not None and args.n_samples < 1:
        raise BadInput(f"--n-samples must be >= 1, got {args.n_samples}")
    if args.data != "synthetic" and not Path(args.data).exists():
        raise BadInput(f"--data {args.data} does not exist (use 'synthetic' or a captures path)")
    overrides = {"sensor": args.sensor} if args.sensor else {}
    if args.sensor:
        from ..bands import get_sensor
        get_sensor(args.sensor)
    recipe = {k: getattr(args, k) for k in ("lr", "batch_size", "contrastive_lambda", "margin")}
    for arch in archs:
        recipe_for(arch, epochs=args.epochs, **recipe)          # bad settings: exit 2 before any work
    for arch in archs:                                          # every output writable before training
        check_output_file(default_checkpoint_path(args.preset, arch, args.out), flag="--out")
    if args.json:
        check_output_file(args.json)
    world, rank = dist_info()
    progress = not args.no_progress
    try:
        prepared = prepare(args.data, archs[0], args.preset, n_samples=args.n_samples, **overrides)
        rows = []
        for arch in archs:
            per_seed = []
            for i, seed in enumerate(seeds):
                out = Path(args.out) / args.preset / f"{arch}.seed{seed}.safetensors"
                model, meta = train_model(arch, args.preset, data=args.data, seed=seed, out=out,
                                          epochs=args.epochs, progress=progress, prepared=prepared,
                                          **recipe, **overrides)
                if rank == 0 and i == 0:
                    from ..checkpoint import save_checkpoint
                    save_checkpoint(default_checkpoint_path(args.preset, arch, args.out), model,
                                    metrics=meta["metrics"], train_info=meta["train_info"])
                per_seed.append({"seed": seed, "accuracy": meta["metrics"]["accuracy"], "f1": meta["metrics"]["f1"],
                                 "epochs_run": meta["train_info"]["epochs_run"],
                                 "seconds_per_epoch": meta["train_info"]["seconds_per_epoch"],
                                 "checkpoint": str(out)})
            rows.append(_row(arch, per_seed, args, PUBLISHED))
        info = meta["train_info"]
    finally:
        if world > 1:
            import torch.distributed as dist
            if dist.is_initialized():
                dist.barrier()
                dist.destroy_process_group()
    if rank != 0:
        return 0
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


def _row(arch, per_seed, args, published):
    am, asd = _mean_std([r["accuracy"] * 100 for r in per_seed])
    fm, fsd = _mean_std([r["f1"] for r in per_seed])
    return {"arch": arch, "accuracy_pct_mean": am, "accuracy_pct_std": asd, "f1_mean": fm, "f1_std": fsd,
            "seconds_per_epoch": float(np.mean([r["seconds_per_epoch"] for r in per_seed])),
            "epochs_run": [r["epochs_run"] for r in per_seed], "per_seed": per_seed,
            "checkpoint": str(Path(args.out) / args.preset / f"{arch}.safetensors"),
            "published_accuracy_pct": published["accuracy_pct"].get(arch),
            "published_f1": published["f1"].get(arch)}


def _print_table(rows, args, info, n_seeds):
    print(f"preset {args.preset}, data {info['source']}: {info['n_train']} train / {info['n_val']} val / "
          f"{info['n_test']} test samples, sequence-level split; mean +- std over {n_seeds} seed(s)")
    hdr = (f"{'arch':<14} {'accuracy (%)':>15} {'F1':>15} {'s/epoch':>8} {'epochs':>8}   "
           f"{'published acc (%)':>17} {'published F1':>13}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        pa, pf = r["published_accuracy_pct"], r["published_f1"]
        pub = f"{pa[0]:>8.2f} +- {pa[1]:<5.2f} {pf[0]:>6.3f} +- {pf[1]:<4.2f}" if pa else ""
        print(f"{r['arch']:<14} {r['accuracy_pct_mean']:>7.2f} +- {r['accuracy_pct_std']:<5.2f}"
              f"{r['f1_mean']:>7.3f} +- {r['f1_std']:<5.3f} {r['seconds_per_epoch']:>8.2f} "
              f"{','.join(map(str, r['epochs_run'])):>8}   {pub}")
    print("published: paper Table I on the real oil-on-soil data with paper-size models; "
          "the rows above are this run's data and preset.", file=sys.stdout)
