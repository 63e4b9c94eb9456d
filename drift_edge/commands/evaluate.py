"""``drift-edge evaluate``: accuracy, macro F1 and confusion matrix of a checkpoint."""
from __future__ import annotations

from ..errors import BadInput
from ._common import add_json

NAME = "evaluate"
HELP = "evaluate a checkpoint on the held-out test split: accuracy, F1, confusion matrix"


def add_arguments(p):
    p.add_argument("--checkpoint", required=True, help="checkpoint written by drift-edge train (.safetensors)")
    p.add_argument("--data", default="synthetic",
                   help="'synthetic' (the checkpoint's own synthetic dataset) or a captures path (default: synthetic)")
    p.add_argument("--split", default="test", choices=("test", "train"), help="split to evaluate (default: test)")
    add_json(p)


def run(args) -> int:
    from ..checkpoint import load_checkpoint
    from ..data import checkpoint_split
    from ..fileio import atomic_write_json, check_output_file
    from ..mdtable import console
    from ..train import TrainData, evaluate_arrays

    if args.json:
        check_output_file(args.json)
    TrainData(args.data)                               # a missing path: exit 2 before loading anything
    model, meta = load_checkpoint(args.checkpoint)
    cfg = model.config
    # the very dataset the checkpoint was trained on (its train_info, checked by load_checkpoint)
    x, y, info = checkpoint_split(args.data, cfg, args.split, meta.get("train_info"))
    if list(info["class_names"]) != list(cfg.class_names):
        raise BadInput(f"data classes {info['class_names']} do not match the checkpoint's {cfg.class_names}")
    res = evaluate_arrays(model, x, y)
    print(f"{cfg.arch} ({cfg.preset}, {meta.get('weights', 'trained')} weights) on {info['source']} "
          f"{args.split} split: {res['n_samples']} samples")
    print(f"accuracy {res['accuracy'] * 100:.2f} %   macro F1 {res['f1']:.3f}")
    print("confusion matrix (rows true, columns predicted):")
    print(console(["true \\ predicted", *cfg.class_names],
                  [[name, *row] for name, row in zip(cfg.class_names, res["confusion_matrix"])], rule=None))
    if args.json:
        atomic_write_json(args.json, {
            "schema_version": 1, "checkpoint": str(args.checkpoint), "arch": cfg.arch, "preset": cfg.preset,
            "weights": meta.get("weights"), "data": args.data, "source": info["source"], "split": args.split,
            "class_names": cfg.class_names, "accuracy": res["accuracy"], "f1": res["f1"],
            "confusion_matrix": res["confusion_matrix"], "n_samples": res["n_samples"]})
        print(f"wrote {args.json}")
    return 0
