"""The main protocol (paper Table I and the computational figures): the four architectures x
seeds through :func:`seed_sweep`, params, GFLOPs and latency, beside the published figures."""
from __future__ import annotations

import statistics
import time
from datetime import datetime, timezone

from .. import mdtable
from ..train import TrainData, recipe_for
from .common import PAPER_SEEDS, PUBLISHED_LABEL, SCHEMA_VERSION, TrainFn, _majority_note, check_seeds
from .sweep import seed_sweep


def measure_latency(model, input_shape, *, threads: int = 1, runs: int = 7, warmup: int = 2) -> dict:
    """Eager fp32 latency of one forward pass at batch 1, in-process, ``threads`` intra-op
    threads (restored afterwards): median and all runs in ms."""
    import torch
    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        model.eval()
        x = torch.rand(1, *tuple(input_shape)[1:])
        times = []
        with torch.inference_mode():
            for i in range(warmup + runs):
                t = time.perf_counter()
                model(x)
                dt = (time.perf_counter() - t) * 1e3
                if i >= warmup:
                    times.append(dt)
    finally:
        torch.set_num_threads(prev)
    return {"median_ms": float(statistics.median(times)), "runs_ms": [round(t, 3) for t in times],
            "threads": threads, "batch": 1, "n_runs": runs, "warmup": warmup}


def _published_pair(v) -> list | None:
    return list(v) if v else None


def paper_protocol(preset: str = "tiny", *, data: str = "synthetic", seeds=PAPER_SEEDS,
                   epochs: int | None = None, archs: list[str] | None = None,
                   n_samples: int | None = None, latency_runs: int = 7, progress: bool = True,
                   train_fn: TrainFn | None = None, difficulty: str = "hard", recipe: str | None = None,
                   checkpoints=None, jobs: int = 1) -> dict:
    """Train every architecture with every seed (:func:`seed_sweep`, the preset's recipe per
    architecture), report test accuracy and macro F1 per run and mean +- std (sample std, ddof=1)
    per architecture; params, GFLOPs (fvcore) and measured eager fp32 latency at 1 thread of the
    first seed's model. ``checkpoints``: each run is written to its seed checkpoint there and a
    finished one is read back (resume; the default checkpoint of the same recipe and seed counts);
    ``jobs``: runs side by side."""
    from ..complexity import model_record
    from ..hostinfo import cpu_model
    from ..models import PUBLISHED, list_models

    t0 = time.perf_counter()
    archs = list(archs or list_models())
    seeds = check_seeds(seeds)
    recipes = {a: recipe_for(a, preset, recipe, epochs=epochs) for a in archs}
    sweep = seed_sweep(preset, archs=archs, seeds=seeds, recipes=recipes,
                       data=TrainData(data, n_samples, difficulty=difficulty), progress=progress,
                       train_fn=train_fn, checkpoints=checkpoints, resume=checkpoints is not None,
                       write_default=False, jobs=jobs)
    table1, compute = [], []
    for s in sweep.summaries():
        table1.append({"arch": s.arch, "seeds": list(s.seeds), "accuracy_mean": s.accuracy_mean,
                       "accuracy_std": s.accuracy_std, "f1_mean": s.f1_mean, "f1_std": s.f1_std,
                       "weights": s.weights,
                       "published_accuracy_pct": _published_pair(PUBLISHED["accuracy_pct"].get(s.arch)),
                       "published_f1": _published_pair(PUBLISHED["f1"].get(s.arch))})
        rec = model_record(s.arch, preset)
        lat = measure_latency(sweep.models[s.arch], rec["input_shape"], threads=1, runs=latency_runs)
        pg = PUBLISHED["gflops"].get(s.arch)
        compute.append({"arch": s.arch, "params": rec["params"], "gflops": rec["gflops"],
                        "n_ratios": rec["n_ratios"], "input_shape": rec["input_shape"],
                        "latency_ms_1thread": lat["median_ms"], "latency": lat,
                        "published_params_m": PUBLISHED["params_m"].get(s.arch),
                        "published_gflops": list(pg) if isinstance(pg, tuple) else pg,
                        "published_latency_ms_1thread": PUBLISHED["latency_ms"].get(s.arch, {}).get("1")})
    runs = [{k: v for k, v in r.to_dict().items() if k != "checkpoint"} for r in sweep.runs]
    return {"schema_version": SCHEMA_VERSION, "experiment": "paper protocol (Table I + computational aspects)",
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "seconds": round(time.perf_counter() - t0, 1), "jobs": jobs,
            "recipes": {a: r.name for a, r in recipes.items()},
            "preset": preset, "data": data, "difficulty": difficulty, "seeds": seeds, "epochs": epochs, "n_samples": n_samples,
            "std": "sample standard deviation over seeds (ddof=1); 0 with one seed",
            "host_cpu": cpu_model(), "runs": runs, "table1": table1, "computational": compute,
            "published": {"label": PUBLISHED_LABEL, "cpu": PUBLISHED["cpu"],
                          "accuracy_pct": {a: list(v) for a, v in PUBLISHED["accuracy_pct"].items()},
                          "f1": {a: list(v) for a, v in PUBLISHED["f1"].items()},
                          "params_m": PUBLISHED["params_m"],
                          "gflops": {a: list(v) if isinstance(v, tuple) else v
                                     for a, v in PUBLISHED["gflops"].items()},
                          "latency_ms": PUBLISHED["latency_ms"]}}




def _pm(mean, std, scale=1.0, nd=2):
    return f"{scale * mean:.{nd}f} +- {scale * std:.{nd}f}"


def _published_pm(v, nd_mean: int, nd_std: int = 2) -> str:
    return "-" if not v else f"{v[0]:.{nd_mean}f} +- {v[1]:.{nd_std}f}"


def _published_compute(r: dict) -> tuple[str, str, str]:
    pp, pg, pl = r["published_params_m"], r["published_gflops"], r["published_latency_ms_1thread"]
    if pp is None and r["arch"] == "concat-fusion":
        return "~2x single-stream", "~2x single-stream", "-" if pl is None else str(pl)
    pgs = "-" if pg is None else (f"{pg[0]}-{pg[1]}" if isinstance(pg, list) else f"{pg}")
    return ("-" if pp is None else f"{pp}M"), pgs, ("-" if pl is None else str(pl))


def paper_markdown(report: dict) -> str:
    ep = report["epochs"] if report["epochs"] is not None else "recipe default"
    seeds = ", ".join(str(s) for s in report["seeds"])
    lines = [f"## Table I: classification results (preset `{report['preset']}`, data `{report['data']}`)", "",
             f"Measured here: seeds {seeds}, epochs {ep}; mean +- sample std over seeds. "
             f"Published figures: {report['published']['label']} (oil-on-soil).", ""]
    if report["data"] == "synthetic":
        lines += ["*Synthetic scenes: not comparable with the published accuracies, which are on real data.*", ""]
    lines += _majority_note(report["runs"])
    lines.append(mdtable.markdown(
        ["method", "accuracy (%)", "F1", "published accuracy (%)", "published F1"],
        [[r["arch"], _pm(r["accuracy_mean"], r["accuracy_std"], 100), _pm(r["f1_mean"], r["f1_std"], 1, 3),
          _published_pm(r["published_accuracy_pct"], 2), _published_pm(r["published_f1"], 3)]
         for r in report["table1"]], align="lrrrr"))
    per_run = []
    for r in report["table1"]:
        cells = {x["seed"]: x for x in report["runs"] if x["arch"] == r["arch"]}
        per_run.append([r["arch"]] + [_run_cell(cells[s]) for s in report["seeds"]])
    lines += ["", "Per run (test accuracy / F1, epochs run):", "",
              mdtable.markdown(["method"] + [f"seed {s}" for s in report["seeds"]], per_run,
                               align="l" + "r" * len(report["seeds"]))]
    lines += _provenance(report)
    n_runs = report["computational"][0]["latency"]["n_runs"] if report["computational"] else 0
    lines += ["", f"## Computational aspects (preset `{report['preset']}`)", "",
              f"Measured here on {report['host_cpu']}: params, fvcore GFLOPs (batch 1) and eager PyTorch "
              f"fp32 latency at 1 thread, batch 1, median of {n_runs} in-process runs. "
              f"Published figures: {report['published']['label']} (`paper` size).", ""]
    lines.append(mdtable.markdown(
        ["method", "params", "GFLOPs", "latency 1 thread (ms)", "published params", "published GFLOPs",
         "published latency 1 thread (ms)"],
        [[r["arch"], _fmt_params(r["params"]), f"{r['gflops']:.4g}", f"{r['latency_ms_1thread']:.2f}",
          *_published_compute(r)] for r in report["computational"]], align="lrrrrrr"))
    lines.append("")
    return "\n".join(lines)


def _run_cell(run: dict) -> str:
    cell = f"{100 * run['accuracy']:.1f} % / {run['f1']:.3f}"
    if run.get("epochs_run") is not None:
        cell += f", {run['epochs_run']} ep"
    return cell + (" (read back)" if run.get("reused") else "")


def _provenance(report: dict) -> list[str]:
    """How the table was made: recipes, held-out size, wall time, runs read back."""
    out = []
    recipes = report.get("recipes") or {}
    if recipes:
        out.append("Recipes: " + ", ".join(f"{a} `{n}`" for a, n in recipes.items()) + ".")
    n_test = sorted({r.get("n_test") for r in report["runs"] if r.get("n_test")})
    if n_test:
        out.append(f"Held-out samples per run: {'/'.join(map(str, n_test))}.")
    if report.get("seconds") is not None:
        back = [f"{r['arch']} seed {r['seed']}" for r in report["runs"] if r.get("reused")]
        out.append(f"Wall time {report['seconds'] / 60:.1f} min on {report['host_cpu']}, "
                   f"{report.get('jobs', 1)} run(s) at a time"
                   + (f"; read back from finished checkpoints of the same recipe, seed and data, not trained in "
                      f"it: {', '.join(back)}" if back else "") + ".")
    return ["", *out] if out else []


def _fmt_params(n: int) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.1f}k"
