"""``drift-edge explain``: Grad-CAM overlays on a false-colour composite of the bands."""
from __future__ import annotations

from pathlib import Path

from ._common import add_force, positive_int

NAME = "explain"
HELP = "Grad-CAM (paper Eqs. 9-10) of a trained checkpoint, as PNG overlays per stream"


def add_arguments(p):
    p.add_argument("--checkpoint", required=True, help="checkpoint written by drift-edge train")
    p.add_argument("--data", default="synthetic", help="synthetic or a captures path (default: synthetic)")
    p.add_argument("--n", type=positive_int, default=4, help="held-out samples to explain (default: 4)")
    p.add_argument("--class", dest="class_name", default=None,
                   help="class to explain (default: each sample's predicted class)")
    p.add_argument("--out", default=None,
                   help="output folder, replaced as a whole (default: reports/explain-<preset>-<arch>); an "
                        "existing folder that drift-edge did not write is refused unless --force")
    add_force(p)


def run(args) -> int:
    import torch

    from ..checkpoint import load_checkpoint
    from ..data import checkpoint_split
    from ..errors import BadInput
    from ..explain import false_colour, gradcam
    from ..fileio import check_output_dir, replace_dir, staging_dir

    if args.n < 1:
        raise BadInput(f"--n must be >= 1, got {args.n}")
    if args.out is not None:
        check_output_dir(args.out, force=args.force)          # before loading anything
    if args.data != "synthetic" and not Path(args.data).exists():
        raise BadInput(f"--data {args.data} does not exist (use 'synthetic' or a captures path)")
    model, meta = load_checkpoint(args.checkpoint)
    cfg = model.config
    class_idx = None
    if args.class_name is not None:
        if args.class_name not in cfg.class_names:
            raise BadInput(f"unknown class {args.class_name!r}; classes: {', '.join(cfg.class_names)}")
        class_idx = cfg.class_names.index(args.class_name)
    out = check_output_dir(args.out or f"reports/explain-{cfg.preset}-{cfg.arch}", force=args.force)
    x, y, _info = checkpoint_split(args.data, cfg, "test", meta.get("train_info"))
    x, y = torch.from_numpy(x[: args.n]), y[: args.n]
    res = gradcam(model, x, class_idx)
    stage = staging_dir(out, kind="explain")
    try:
        _write_pngs(stage, x, y, res, cfg, meta.get("weights", "trained"), false_colour)
        replace_dir(stage, out, force=args.force)
    except BaseException:
        import shutil
        shutil.rmtree(stage, ignore_errors=True)
        raise
    print(f"wrote {len(x)} Grad-CAM overlays ({', '.join(res['maps'])}) to {out}/")
    return 0


def _write_pngs(folder: Path, x, y, res, cfg, weights: str, false_colour) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rgb = false_colour(x, cfg.band_names).numpy()
    probs = res["logits"].softmax(1).numpy()
    targets = list(res["maps"])
    for i in range(len(x)):
        fig, axes = plt.subplots(1, 1 + len(targets), figsize=(3 * (1 + len(targets)), 3.2))
        axes[0].imshow(rgb[i])
        axes[0].set_title(f"false colour\ntrue: {cfg.class_names[int(y[i])]}", fontsize=9)
        c = int(res["class_idx"][i])
        for ax, t in zip(axes[1:], targets):
            ax.imshow(rgb[i])
            ax.imshow(res["maps"][t][i].numpy(), cmap="jet", alpha=0.45, vmin=0, vmax=1)
            ax.set_title(f"{t}\nclass {cfg.class_names[c]} p={probs[i, c]:.2f}", fontsize=9)
        for ax in axes:
            ax.axis("off")
        note = " (RANDOM WEIGHTS: maps not meaningful)" if weights != "trained" else ""
        fig.suptitle(f"{cfg.arch} ({cfg.preset}) Grad-CAM, sample {i}{note}", fontsize=10)
        fig.tight_layout()
        fig.savefig(folder / f"gradcam_{i:03d}.png", dpi=90)
        plt.close(fig)
