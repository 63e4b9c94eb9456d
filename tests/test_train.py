import json
import os
import pickle

import numpy as np
import pytest
import torch

from drift_edge import train as T
from drift_edge.checkpoint import load_checkpoint
from drift_edge.cli import main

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
    assert (drift.optimizer, drift.label_smoothing, drift.schedule, drift.patience, drift.epochs) == \
        ("adamw", 0.1, "cosine", 5, 20)
    with pytest.raises(ValueError):
        T.recipe_for("drift", lr=-1.0)


def test_default_checkpoint_path():
    assert str(T.default_checkpoint_path("tiny", "drift", "ck")) == os.path.join("ck", "tiny", "drift.safetensors")


def test_train_model_saves_a_complete_checkpoint(tmp_path):
    out = tmp_path / "m.safetensors"
    model, meta = T.train_model("drift", "tiny", seed=7, out=out, epochs=1, progress=False, n_samples=N,
                                contrastive_lambda=0.1, margin=1.0)
    assert meta["train_info"]["contrastive_applied"] and meta["train_info"]["epochs_run"] == 1
    for k in ("data", "seed", "epochs_run", "seconds_per_epoch"):
        assert k in meta["train_info"]
    assert 0.0 <= meta["metrics"]["accuracy"] <= 1.0 and "f1" in meta["metrics"]
    loaded, m2 = load_checkpoint(out)
    assert m2["train_info"]["seed"] == 7 and m2["metrics"]["f1"] == meta["metrics"]["f1"]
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

    monkeypatch.setattr(T, "evaluate_arrays", worse_every_epoch)
    _, meta = T.train_model("drift", "tiny", epochs=10, patience=2, progress=False, n_samples=N)
    assert meta["train_info"]["epochs_run"] == 3          # best at epoch 1, then 2 without gain
    _, meta = T.train_model("raw-only", "tiny", epochs=3, patience=1, progress=False, n_samples=N)
    assert meta["train_info"]["epochs_run"] == 3          # baselines: no early stopping


def test_ensure_checkpoint_trains_once(tmp_path, monkeypatch):
    calls = []
    real = T.train_model

    def spy(*a, **k):
        calls.append(a)
        return real(*a, epochs=1, n_samples=N, **{kk: v for kk, v in k.items() if kk != "epochs"})

    monkeypatch.setattr(T, "train_model", spy)
    p = T.ensure_checkpoint("tiny", "raw-only", root=tmp_path, progress=False)
    assert p == tmp_path / "tiny" / "raw-only.safetensors" and p.is_file()
    assert T.ensure_checkpoint("tiny", "raw-only", root=tmp_path, progress=False) == p
    assert len(calls) == 1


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
