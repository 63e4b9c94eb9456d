import json
import os
import pickle

import numpy as np
import pytest
import torch

from drift_edge import train as T
from drift_edge.train import loop, runs
from drift_edge.checkpoint import load_checkpoint
from drift_edge.cli import main
from drift_edge.errors import BadInput
from drift_edge.models import make_config

N = 96   # tiny synthetic dataset: 12 sequences of 8 frames


def test_contrastive_loss_matches_eq7_by_hand():
    z = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    y = torch.tensor([0, 0, 1])
    m = 2.0
    # pairs: (0,1) same d2=1 -> 1; (0,2) diff d2=4 -> max(0, 2-4)=0; (1,2) diff d2=5 -> 0
    assert T.contrastive_loss(z, y, m).item() == pytest.approx(1 / 3)
    y2 = torch.tensor([0, 1, 1])   # (0,1) diff d2=1 -> 1; (0,2) diff -> 0; (1,2) same d2=5 -> 5
    assert T.contrastive_loss(z, y2, m).item() == pytest.approx(2.0)
    assert T.contrastive_loss(z[:1], y[:1], m).item() == 0.0


def test_recipes_follow_the_paper():
    base, drift = T.recipe_for("raw-only"), T.recipe_for("drift")
    assert (base.optimizer, base.lr, base.label_smoothing, base.early_stopping) == ("adam", 1e-4, 0.0, False)
    assert (drift.optimizer, drift.weight_decay, drift.label_smoothing, drift.schedule, drift.patience,
            drift.epochs, drift.early_stopping) == ("adamw", 0.01, 0.1, "cosine", 5, 20, True)
    with pytest.raises(ValueError):
        T.recipe_for("drift", lr=-1.0)


def test_recipe_takes_the_presets_learning_rate_unless_given():
    assert T.recipe_for("drift", "tiny").lr == T.PRESET_LR["tiny"]
    assert T.recipe_for("drift", "edge", "paper").lr == 1e-4
    assert T.recipe_for("drift", "paper").lr == 1e-4
    assert T.recipe_for("drift", "tiny", lr=5e-4).lr == 5e-4
    assert T.recipe_for("drift", "tiny", lr=None, epochs=None) == T.recipe_for("drift", "tiny")  # unset flags


def test_recipe_is_frozen_validated_and_round_trips():
    r = T.recipe_for("drift", "tiny", epochs=3)
    with pytest.raises(AttributeError):
        r.epochs = 4
    with pytest.raises(BadInput, match="batch_size"):
        T.Recipe(batch_size=1)
    with pytest.raises(BadInput, match="unknown training setting.*momentum"):
        r.replace(momentum=0.9)
    assert T.Recipe.from_dict(json.loads(json.dumps(r.to_dict()))) == r
    with pytest.raises(BadInput, match="unknown training setting"):
        T.Recipe.from_dict({**r.to_dict(), "warmup": 1})


def test_default_checkpoint_path():
    assert str(T.default_checkpoint_path("tiny", "drift", "ck")) == os.path.join("ck", "tiny", "drift.safetensors")


def test_train_model_saves_a_complete_checkpoint(tmp_path):
    out = tmp_path / "m.safetensors"
    recipe = T.recipe_for("drift", "tiny", epochs=1, contrastive_lambda=0.1, margin=1.0)
    model, meta = T.train_model("drift", "tiny", recipe=recipe, data=T.TrainData(n_samples=N), seed=7, out=out,
                                progress=False)
    assert meta["train_info"]["contrastive_applied"] and meta["train_info"]["epochs_run"] == 1
    assert meta["train_info"]["recipe"] == recipe.to_dict() and meta["path"] == str(out)
    for k in ("data", "seed", "epochs_run", "seconds_per_epoch"):
        assert k in meta["train_info"]
    assert 0.0 <= meta["metrics"]["accuracy"] <= 1.0 and "f1" in meta["metrics"]
    loaded, m2 = load_checkpoint(out)
    assert m2["train_info"]["seed"] == 7 and m2["metrics"]["f1"] == meta["metrics"]["f1"]
    assert T.Recipe.from_dict(m2["train_info"]["recipe"]) == recipe
    cfg = loaded.config
    assert cfg.band_mean is not None and len(cfg.ratio_std) == 30 and cfg.class_names == ["soil", "oil"]
    assert torch.allclose(loaded.norm_raw.mean.flatten(), torch.tensor(cfg.band_mean))
    assert {"torch", "numpy", "safetensors"} <= set(m2["versions"])
    x = torch.rand(3, 6, 32, 32)
    assert torch.allclose(loaded(x), model.eval()(x), atol=1e-6)


def test_early_stopping_stops_after_patience(monkeypatch):
    calls = {"n": 0}
    real = T.evaluate_arrays

    def worse_every_epoch(model, x, y):
        r = real(model, x, y)
        calls["n"] += 1
        r["loss"] = float(calls["n"])     # validation loss only ever rises
        return r

    monkeypatch.setattr(loop, "evaluate_arrays", worse_every_epoch)
    overrides = {"input_size": (16, 16)}
    x, y, seqs = _separable()
    d = T.prepare_arrays(x, y, seqs, ["soil", "oil"], make_config("drift", "tiny", **overrides))
    _, meta = T.train_model("drift", "tiny", recipe=T.recipe_for("drift", "tiny", epochs=10, patience=2),
                            prepared=d, model_overrides=overrides, progress=False)
    assert meta["train_info"]["epochs_run"] == 3          # best at epoch 1, then 2 without gain
    _, meta = T.train_model("raw-only", "tiny", recipe=T.recipe_for("raw-only", "tiny", epochs=3, patience=1),
                            prepared=d, model_overrides=overrides, progress=False)
    assert meta["train_info"]["epochs_run"] == 3          # baselines: no early stopping


def test_ensure_checkpoint_trains_once(tmp_path, monkeypatch):
    calls = []
    real = T.train_model

    def spy(arch, preset, **k):
        calls.append((arch, preset, k["seed"], k["data"]))
        return real(arch, preset, **{**k, "recipe": T.recipe_for(arch, preset, epochs=1),
                                     "data": T.TrainData(n_samples=N)})

    monkeypatch.setattr(runs, "train_model", spy)
    p = T.ensure_checkpoint("tiny", "raw-only", root=tmp_path, progress=False)
    assert p == tmp_path / "tiny" / "raw-only.safetensors" and p.is_file()
    assert T.ensure_checkpoint("tiny", "raw-only", root=tmp_path, progress=False) == p
    assert calls == [("raw-only", "tiny", 42, T.TrainData("synthetic"))]


def _separable(n_seq=24, per_seq=4, size=16, seed=0):
    """Two classes told apart by the NIR/red balance (vegetation-like vs soil-like), under a random
    illumination gain per sample: separable by the raw bands and by their ratios alike."""
    rng = np.random.default_rng(seed)
    seqs = np.repeat(np.arange(n_seq), per_seq)
    y = (seqs % 2).astype(np.int64)
    x = rng.uniform(0.2, 0.4, size=(len(y), 6, size, size)).astype(np.float32)
    x[y == 1, 4] *= 2.5
    x[y == 0, 2] *= 2.5
    x *= rng.uniform(0.5, 2.0, size=(len(y), 1, 1, 1)).astype(np.float32)
    return x, y, seqs


def test_every_architecture_learns_a_separable_task_in_a_few_epochs(arch):
    overrides = {"input_size": (16, 16)}
    x, y, seqs = _separable()
    d = T.prepare_arrays(x, y, seqs, ["soil", "oil"], make_config(arch, "tiny", **overrides))
    chance = np.bincount(d.y[d.test]).max() / len(d.test)
    model, meta = T.train_model(arch, "tiny", recipe=T.recipe_for(arch, "tiny", epochs=3), prepared=d,
                                model_overrides=overrides, progress=False)
    acc = meta["metrics"]["accuracy"]
    assert chance <= 0.6 and acc >= 0.9, f"{arch}: test accuracy {acc:.2f} after 3 epochs, chance {chance:.2f}"
    assert meta["train_info"]["data"] == "arrays" and meta["train_info"]["n_test"] == len(d.test)


def test_a_prepared_dataset_is_refused_for_another_model_or_data():
    x, y, seqs = _separable()
    d = T.prepare_arrays(x, y, seqs, ["soil", "oil"], make_config("ratio-only", "tiny", input_size=(16, 16),
                                                                   ratio_pairs=[(4, 2)]))
    with pytest.raises(BadInput, match="prepared dataset"):
        T.train_model("ratio-only", "tiny", prepared=d, model_overrides={"input_size": (16, 16)}, progress=False)
    with pytest.raises(BadInput, match="differs from the prepared"):
        T.train_model("ratio-only", "tiny", prepared=d, data=T.TrainData(n_samples=N), progress=False)
    with pytest.raises(BadInput, match="shape"):
        T.prepare_arrays(x[:, :5], y, seqs, ["soil", "oil"], make_config("raw-only", "tiny", input_size=(16, 16)))


def test_no_recipe_of_the_paper_augments():
    for arch in ("raw-only", "ratio-only", "concat-fusion", "drift"):
        assert T.batch_augmenter(T.recipe_for(arch, "tiny"), seed=42) is None


def test_augmentation_hook_transforms_every_training_batch_and_nothing_else(monkeypatch):
    """The hook drift_edge.data.augment plugs into: what it returns is what the model trains on,
    for every training batch of every epoch, never the validation or test data."""
    x, y, seqs = _separable()
    overrides = {"input_size": (16, 16)}
    d = T.prepare_arrays(x, y, seqs, ["soil", "oil"], make_config("raw-only", "tiny", **overrides))
    recipe = T.recipe_for("raw-only", "tiny", epochs=2, batch_size=8)
    seen, asked = [], []

    def hook(transform):
        def make(r, *, seed, rank=0):
            asked.append((r, seed, rank))
            return transform
        return make

    def record(xb):
        seen.append(xb.shape[0])
        return xb

    def train(transform):
        monkeypatch.setattr(loop, "batch_augmenter", hook(transform))
        m, _ = T.train_model("raw-only", "tiny", recipe=recipe, prepared=d, seed=3, model_overrides=overrides,
                             progress=False)
        return torch.cat([p.detach().flatten() for p in m.parameters()])

    identity = train(record)
    assert asked == [(recipe, 3, 0)]
    assert sum(seen) == 2 * len(d.fit) and max(seen) == 8            # every fit sample, each epoch, nothing more
    monkeypatch.undo()
    plain, _ = T.train_model("raw-only", "tiny", recipe=recipe, prepared=d, seed=3, model_overrides=overrides,
                             progress=False)
    torch.testing.assert_close(identity, torch.cat([p.detach().flatten() for p in plain.parameters()]))
    flipped = train(lambda xb: xb.flip(3) * 0.5)
    assert not torch.allclose(flipped, identity)                      # the transformed batch is what trains


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("train")
    rc = main(["train", "--preset", "tiny", "--arch", "raw-only,drift", "--seeds", "42,7", "--epochs", "1",
               "--n-samples", str(N), "--out", str(d / "ck"), "--json", str(d / "t.json"), "--no-progress"])
    assert rc == 0
    return d


def test_cli_train_writes_table_json_and_checkpoints(trained, capsys):
    res = json.loads((trained / "t.json").read_text())
    assert res["seeds"] == [42, 7] and [r["arch"] for r in res["results"]] == ["raw-only", "drift"]
    for r in res["results"]:
        accs = [s["accuracy"] * 100 for s in r["per_seed"]]
        assert r["accuracy_pct_mean"] == pytest.approx(np.mean(accs))
        assert r["accuracy_pct_std"] == pytest.approx(np.std(accs, ddof=1))
        assert r["published_accuracy_pct"] is not None and r["seconds_per_epoch"] > 0
        for s in (42, 7):
            assert (trained / "ck" / "tiny" / f"{r['arch']}.seed{s}.safetensors").is_file()
        _, meta = load_checkpoint(trained / "ck" / "tiny" / f"{r['arch']}.safetensors")
        assert meta["train_info"]["seed"] == 42
    assert "real oil-on-soil" in res["published"]["note"]


def test_cli_evaluate(trained, tmp_path, capsys):
    ck = trained / "ck" / "tiny" / "drift.safetensors"
    rc = main(["evaluate", "--checkpoint", str(ck), "--json", str(tmp_path / "e.json")])
    out = capsys.readouterr().out
    assert rc == 0 and "confusion matrix" in out
    e = json.loads((tmp_path / "e.json").read_text())
    _, meta = load_checkpoint(ck)
    assert e["accuracy"] == pytest.approx(meta["metrics"]["accuracy"])   # same test split as training
    assert np.array(e["confusion_matrix"]).sum() == e["n_samples"] == meta["metrics"]["n_test"]
    assert main(["evaluate", "--checkpoint", str(ck), "--data", str(tmp_path / "missing")]) == 2


class _Hostile:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _one_line_exit_2(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    return err[0]


def test_evaluate_refuses_hostile_corrupt_and_truncated_files(trained, tmp_path, capsys):
    marker = tmp_path / "PWNED"
    evil = tmp_path / "evil.pt"
    with open(evil, "wb") as f:
        pickle.dump({"state_dict": {}, "meta": _Hostile(marker)}, f, protocol=2)
    msg = _one_line_exit_2(["evaluate", "--checkpoint", str(evil)], capsys)
    assert "refused" in msg and not marker.exists()
    torch.save({"state_dict": {}, "meta": _Hostile(marker)}, tmp_path / "evil2.pt")
    _one_line_exit_2(["evaluate", "--checkpoint", str(tmp_path / "evil2.pt")], capsys)
    assert not marker.exists()
    good = (trained / "ck" / "tiny" / "drift.safetensors").read_bytes()
    (tmp_path / "trunc.safetensors").write_bytes(good[: len(good) // 2])
    assert "corrupt or truncated" in _one_line_exit_2(
        ["evaluate", "--checkpoint", str(tmp_path / "trunc.safetensors")], capsys)
    (tmp_path / "junk.safetensors").write_bytes(os.urandom(4096))
    _one_line_exit_2(["evaluate", "--checkpoint", str(tmp_path / "junk.safetensors")], capsys)
    _one_line_exit_2(["evaluate", "--checkpoint", str(tmp_path / "absent.safetensors")], capsys)


def test_plateau_recipe_is_named_and_the_paper_recipe_reproduces_the_paper():
    edge = {a: T.recipe_for(a, "edge") for a in ("raw-only", "drift")}
    assert {r.name for r in edge.values()} == {"plateau"}               # the edge default
    assert all((r.monitor, r.patience, r.schedule, r.early_stopping) == ("accuracy", 5, "cosine", True)
               for r in edge.values())
    assert all(r.min_epochs >= 6 and r.epochs >= r.min_epochs for r in edge.values())
    assert (edge["raw-only"].optimizer, edge["drift"].optimizer) == ("adam", "adamw")   # the paper's optimisers
    paper = T.recipe_for("drift", "edge", "paper")
    assert (paper.name, paper.monitor, paper.lr, paper.epochs, paper.min_epochs) == ("paper", "loss", 1e-4, 20, 0)
    assert T.recipe_for("drift", "tiny").name == "paper"
    assert T.Recipe.from_dict(edge["drift"].to_dict()) == edge["drift"]
    with pytest.raises(BadInput, match="unknown recipe"):
        T.recipe_for("drift", "edge", "fast")
    with pytest.raises(BadInput, match="monitor"):
        T.Recipe(monitor="f1")


def _fit_with_val(monkeypatch, accs, recipe):
    """Train on a tiny separable task while validation reports ``accs`` epoch by epoch."""
    it = iter(accs)
    real = T.evaluate_arrays

    def scripted(model, x, y):
        r = real(model, x, y)
        r["accuracy"], r["loss"] = next(it), 1.0
        return r

    monkeypatch.setattr(loop, "evaluate_arrays", scripted)
    overrides = {"input_size": (16, 16)}
    x, y, seqs = _separable()
    d = T.prepare_arrays(x, y, seqs, ["soil", "oil"], make_config("raw-only", "tiny", **overrides))
    return T.train_model("raw-only", "tiny", recipe=recipe, prepared=d, model_overrides=overrides, progress=False)[1]


def test_accuracy_patience_waits_for_min_epochs_and_records_the_plateau(monkeypatch):
    accs = [0.5, 0.6, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]
    r = T.recipe_for("raw-only", "tiny", epochs=12, early_stopping=True, monitor="accuracy", patience=2,
                     min_epochs=8)
    ti = _fit_with_val(monkeypatch, accs + [0.0], r)["train_info"]
    assert ti["epochs_run"] == 8                     # no gain after epoch 3, but not before min_epochs
    assert ti["best_epoch"] == 3 and ti["stop_reason"].startswith("early stop: no val-accuracy gain")
    assert ti["recipe_name"] == "paper" and ti["plateau_gain_last5_pts"] == 0.0


def test_plateau_gain_counts_what_the_last_five_epochs_added():
    h = [{"val_accuracy": a} for a in (0.5, 0.6, 0.62, 0.63, 0.64, 0.65, 0.66)]
    assert T.plateau_gain(h) == pytest.approx(6.0)      # best before: 60 %, best of the last five: 66 %
    assert T.plateau_gain(h[:5]) is None                # too few epochs to say
    assert T.plateau_gain([{"val_accuracy": a} for a in (0.7, 0.7, 0.69, 0.7, 0.7, 0.7)]) == 0.0


def test_training_without_the_held_out_side_generates_none_of_it(monkeypatch):
    from drift_edge.data.synthetic import sides as synthetic_sides
    sides = []
    real = synthetic_sides.generate_side
    monkeypatch.setattr(synthetic_sides, "generate_side", lambda sensor, side, *a, **k: sides.append(side) or
                        real(sensor, side, *a, **k))
    data = T.TrainData(n_samples=96, n_test=48, seed=3)
    _, meta = T.train_model("raw-only", "tiny", recipe=T.recipe_for("raw-only", "tiny", epochs=1), data=data,
                            progress=False, evaluate_test=False)
    assert sides == ["train"]
    assert meta["metrics"]["evaluated"] is False and "accuracy" not in meta["metrics"]
    assert meta["train_info"]["data_spec"]["n_test"] == 48 and meta["train_info"]["n_test"] == 48
