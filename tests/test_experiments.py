"""The paper's experiments: single band-ratio study (Table II) and the protocol (Table I)."""
import json

import numpy as np
import pytest
import torch

from drift_edge.bands import all_ordered_pairs, pair_names
from drift_edge.cli import main
from drift_edge.checkpoint import load_checkpoint
from drift_edge.errors import BadInput
from drift_edge.experiments import (TABLE2_PUBLISHED, check_seeds, mean_std, measure_latency, paper_markdown,
                                    paper_protocol, ratio_experiment, ratio_markdown, seed_sweep, summarize,
                                    table2_pair_order)
from drift_edge.models import PUBLISHED, create_model, list_models
from drift_edge.train import TrainData, recipe_for


def test_table2_order_covers_all_30_pairs_paper_order_first():
    order = table2_pair_order(6)
    assert len(order) == 30 and len(set(order)) == 30
    assert set(order) == set(all_ordered_pairs(6))
    names = pair_names(order)
    assert names[:27] == [n for n, _ in TABLE2_PUBLISHED]
    assert sorted(names[27:]) == ["B5/B2", "B5/B3", "B6/B1"]      # not printed in the paper
    # transcription spot checks against the paper's Table II
    pub = dict(TABLE2_PUBLISHED)
    assert pub["B6/B2"] == 99.9 and pub["B2/B3"] == 85.0 and pub["B3/B2"] == 99.7 and pub["B1/B6"] == 97.5
    # ten bands: all 90 ordered pairs, lexicographic
    assert table2_pair_order(10) == all_ordered_pairs(10)


def _fast_train(calls):
    """Build the real ratio-only model the experiment asks for, skip the optimisation, report a
    pair-specific test accuracy so the layout can be checked cell by cell."""
    def train(arch, preset, *, recipe, data, prepared, seed, model_overrides, out, progress):
        calls.append({"arch": arch, "preset": preset, "seed": seed, "recipe": recipe, "data": data,
                      "prepared": prepared, **model_overrides})
        model = create_model(arch, preset, **model_overrides)
        (p, q), = model.config.ratio_pairs
        return model, {"metrics": {"accuracy": (10 * p + q) / 100, "f1": 0.5, "n_test": 7,
                                   "confusion_matrix": [[1, 2], [3, 1]]},
                       "train_info": {"epochs_run": recipe.epochs}}
    return train


def test_ratio_experiment_trains_one_model_per_pair_and_lays_out_table2():
    calls = []
    rep = ratio_experiment("tiny", epochs=3, progress=False, train_fn=_fast_train(calls))
    assert len(calls) == 30
    assert all(c["arch"] == "ratio-only" and len(c["ratio_pairs"]) == 1 and c["recipe"] == recipe_for(
        "ratio-only", "tiny", epochs=3) and c["prepared"] is None for c in calls)
    assert [tuple(c["ratio_pairs"][0]) for c in calls] == table2_pair_order(6)
    rows = rep["results"]
    assert [r["name"] for r in rows] == pair_names(table2_pair_order(6))
    for r in rows:
        p, q = r["pair"]
        assert r["accuracy"] == pytest.approx((10 * p + q) / 100)
        assert r["published_accuracy_pct"] == dict(TABLE2_PUBLISHED).get(r["name"])
        assert r["majority_class_accuracy"] == pytest.approx(4 / 7)
    assert rows[0]["band_names"] == "blue/green"
    md = ratio_markdown(rep)
    measured = md.split("### Measured here")[1].split("###")[0]
    grid = [ln for ln in measured.splitlines() if ln.startswith("| B")]
    assert len(grid) == 10                              # 30 cells, 3 per row
    # B1/B2 -> (0,1) -> 1.0 %, B2/B1 -> (1,0) -> 10.0 %, B1/B3 -> (0,2) -> 2.0 %
    assert grid[0] == "| B1/B2 | 1.0 | B2/B1 | 10.0 | B1/B3 | 2.0 |"
    assert all(n in measured for n in pair_names(all_ordered_pairs(6)))
    published = md.split("published (paper Table II), real oil-on-soil data")[1]
    assert "| B1/B2 | 98.4 | B2/B1 | 92.7 | B1/B3 | 98.5 |" in published
    assert "| B6/B2 | 99.9 | B6/B3 | 94.2 | B6/B4 | 98.5 |" in published


def test_ratios_command_trains_a_real_pair(tmp_path):
    out = tmp_path / "ratios"
    rc = main(["ratios", "--pairs", "B6/B2", "--epochs", "1", "--n-samples", "96", "--out", str(out),
               "--json", str(tmp_path / "r.json")])
    assert rc == 0
    rep = json.loads((out / "ratios.json").read_text())
    assert rep == json.loads((tmp_path / "r.json").read_text())
    (row,) = rep["results"]
    assert row["pair"] == [5, 1] and row["name"] == "B6/B2" and row["band_names"] == "panchromatic/green"
    assert row["epochs_run"] == 1 and row["n_test"] > 0 and 0.0 <= row["accuracy"] <= 1.0
    assert row["published_accuracy_pct"] == 99.9
    md = (out / "ratios.md").read_text()
    assert "| B6/B2 | " in md and "published" in md


def test_ratios_command_rejects_bad_pairs(tmp_path, capsys):
    assert main(["ratios", "--pairs", "B1/B1", "--out", str(tmp_path)]) == 2
    assert main(["ratios", "--pairs", "B1/B9", "--out", str(tmp_path)]) == 2
    assert main(["ratios", "--epochs", "0", "--out", str(tmp_path)]) == 2


def test_mean_std_is_sample_std():
    m, s = mean_std([0.5, 0.7, 0.9])
    assert m == pytest.approx(0.7) and s == pytest.approx(0.2)
    assert mean_std([0.4]) == (0.4, 0.0)
    assert mean_std(iter([1, 3])) == (2.0, pytest.approx(np.sqrt(2)))
    with pytest.raises(ValueError):
        mean_std([])


@pytest.mark.parametrize("seeds", [[], [42, 42], [1.5], [True]])
def test_check_seeds_refuses_empty_duplicate_and_non_integer_seeds(seeds):
    with pytest.raises(BadInput, match="--seeds"):
        check_seeds(seeds)


def _sweep_train(calls):
    """Real models, no optimisation: accuracy ``seed / 100``, F1 by architecture."""
    def train(arch, preset, *, recipe, data, prepared, seed, model_overrides, out, progress):
        calls.append((arch, seed, recipe.epochs, data, out))
        model = create_model(arch, preset, **model_overrides)
        return model, {"metrics": {"accuracy": seed / 100, "f1": len(arch) / 100, "n_test": 4,
                                   "confusion_matrix": [[3, 0], [1, 0]]},
                       "train_info": {"epochs_run": recipe.epochs, "seed": seed, "seconds_per_epoch": 0.5}}
    return train


def test_seed_sweep_trains_each_arch_with_each_seed_and_writes_the_first_as_default(tmp_path):
    calls, archs = [], ["raw-only", "drift"]
    data = TrainData(n_samples=96)
    sweep = seed_sweep("tiny", archs=archs, seeds=[7, 21, 42], data=data, checkpoints=tmp_path, progress=False,
                       recipes={"drift": recipe_for("drift", "tiny", epochs=2)}, train_fn=_sweep_train(calls))
    assert [(a, s) for a, s, *_ in calls] == [(a, s) for a in archs for s in (7, 21, 42)]
    assert {(a, e) for a, _, e, *_ in calls} == {("raw-only", 20), ("drift", 2)}   # given recipe, else the paper's
    assert all(d == data for *_, d, _ in calls)
    assert [c[-1] for c in calls] == [tmp_path / "tiny" / f"{a}.seed{s}.safetensors" for a in archs for s in (7, 21, 42)]
    assert [r.checkpoint for r in sweep.runs] == [str(c[-1]) for c in calls]
    assert list(sweep.models) == archs and sweep.train_info["seed"] == 7
    for arch in archs:
        _, meta = load_checkpoint(tmp_path / "tiny" / f"{arch}.safetensors")
        assert meta["train_info"]["seed"] == 7                          # the default holds the first seed
    (raw, drift) = sweep.summaries()
    assert (raw.arch, raw.seeds, raw.epochs_run, drift.epochs_run) == ("raw-only", (7, 21, 42), (20,) * 3, (2,) * 3)
    assert raw.accuracy_mean == pytest.approx(0.7 / 3) and raw.accuracy_std == pytest.approx(np.std([.07, .21, .42], ddof=1))
    assert drift.f1_mean == pytest.approx(0.05) and drift.f1_std == 0.0 and raw.seconds_per_epoch == 0.5
    assert sweep.runs[0].majority_class_accuracy == pytest.approx(0.75)
    assert summarize(sweep.runs[3:]) == [drift]


def test_seed_sweep_writes_nothing_without_a_checkpoint_root(tmp_path, monkeypatch):
    calls = []
    monkeypatch.chdir(tmp_path)
    seed_sweep("tiny", archs=["raw-only"], seeds=[1], progress=False, train_fn=_sweep_train(calls))
    assert calls[0][-1] is None and not list(tmp_path.iterdir())


def test_paper_markdown_lays_out_table1_and_the_computational_table():
    calls = []
    rep = paper_protocol("tiny", seeds=[42, 7], archs=["raw-only", "drift"], latency_runs=1, progress=False,
                         train_fn=_sweep_train(calls))
    md = paper_markdown(rep)
    assert "| method | accuracy (%) | F1 | published accuracy (%) | published F1 |\n|---|---:|---:|---:|---:|" in md
    assert f"| raw-only | 24.50 +- {100 * np.std([.42, .07], ddof=1):.2f} | 0.080 +- 0.000 | 78.95 +- 0.11 |" in md
    assert "| drift | 42.0 % / 0.050, 20 ep | 7.0 % / 0.050, 20 ep |" in md and "Recipes: raw-only `paper`" in md
    assert "Wall time " in md and "read back" not in md
    assert "| drift | 200.1k | " in md and "| 48.67M | 8.34 | 180.77 |" in md


def test_measure_latency_median_of_runs_and_threads_restored():
    before = torch.get_num_threads()
    model = create_model("raw-only", "tiny")
    lat = measure_latency(model, model.config.input_shape, threads=1, runs=3, warmup=1)
    assert len(lat["runs_ms"]) == 3 and lat["threads"] == 1
    assert lat["median_ms"] == pytest.approx(float(np.median(lat["runs_ms"])), abs=1e-3)
    assert lat["median_ms"] > 0
    assert torch.get_num_threads() == before


def test_paper_protocol_rejects_bad_seeds():
    with pytest.raises(ValueError):
        paper_protocol("tiny", seeds=[42, 42], progress=False)
    with pytest.raises(ValueError):
        paper_protocol("tiny", seeds=[], progress=False)


def test_paper_command_writes_table1_with_seeds(tmp_path):
    out = tmp_path / "paper"
    archs, seeds = ["raw-only", "drift"], [42, 7]
    rc = main(["paper", "--arch", ",".join(archs), "--seeds", "42,7", "--epochs", "1", "--n-samples", "96",
               "--latency-runs", "2", "--out", str(out), "--checkpoints-root", str(tmp_path / "checkpoints")])
    assert rc == 0     # its own checkpoints: the repository's checkpoints/ holds whatever this machine trained
    rep = json.loads((out / "paper.json").read_text())
    assert rep["seeds"] == seeds
    assert [r["arch"] for r in rep["table1"]] == archs
    assert len(rep["runs"]) == 4
    for t in rep["table1"]:
        runs = [r for r in rep["runs"] if r["arch"] == t["arch"]]
        assert [r["seed"] for r in runs] == seeds
        assert all(r["epochs_run"] == 1 and r["n_test"] > 0 for r in runs)
        accs = [r["accuracy"] for r in runs]
        assert t["accuracy_mean"] == pytest.approx(np.mean(accs))
        assert t["accuracy_std"] == pytest.approx(np.std(accs, ddof=1))
        assert t["f1_mean"] == pytest.approx(np.mean([r["f1"] for r in runs]))
        assert t["published_accuracy_pct"] == list(PUBLISHED["accuracy_pct"][t["arch"]])
    comp = {c["arch"]: c for c in rep["computational"]}
    assert list(comp) == archs
    assert comp["drift"]["params"] > comp["raw-only"]["params"] > 0
    assert comp["drift"]["published_params_m"] == 48.67
    assert all(c["latency_ms_1thread"] > 0 and c["latency"]["n_runs"] == 2 for c in comp.values())
    assert rep["host_cpu"]
    md = (out / "paper.md").read_text()
    table1 = [ln for ln in md.split("## Computational")[0].splitlines()
              if ln.startswith("| ") and ln.split("|")[1].strip() in archs]
    assert len(table1) == 4                               # Table I rows + per-run rows
    assert md.count("+-") >= 8 and "published, i7-10700 / real data" in md
    assert "94.50 +- 0.80" in md and "180.77" in md


def test_paper_protocol_defaults_to_every_architecture_and_the_papers_seeds():
    calls = []
    rep = paper_protocol("tiny", latency_runs=1, progress=False, train_fn=_sweep_train(calls))
    assert rep["seeds"] == [42, 7, 21] and [t["arch"] for t in rep["table1"]] == list_models()
    assert [(a, s) for a, s, *_ in calls] == [(a, s) for a in list_models() for s in (42, 7, 21)]
