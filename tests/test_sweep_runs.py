"""A seed sweep resumes from finished checkpoints of the same training, refuses to overwrite one
of another, and trains side by side in separate processes (drift_edge.sweep_runs)."""
from __future__ import annotations

import pytest

from drift_edge.checkpoint import load_checkpoint
from drift_edge.errors import BadInput
from drift_edge.experiments import seed_checkpoint_path, seed_sweep
from drift_edge.sweep_runs import same_training
from drift_edge.train import TrainData, default_checkpoint_path, recipe_for, train_model

DATA = TrainData(n_samples=96, n_test=64)
ONE_EPOCH = {"raw-only": recipe_for("raw-only", "tiny", epochs=1)}


def _sweep(root, **kw):
    return seed_sweep("tiny", archs=["raw-only"], data=DATA, recipes=kw.pop("recipes", ONE_EPOCH),
                      checkpoints=root, progress=False, **kw)


def test_a_finished_run_is_read_back_not_trained(tmp_path):
    first = _sweep(tmp_path, seeds=[3])
    path = seed_checkpoint_path(tmp_path, "tiny", "raw-only", 3)
    stamp = path.stat().st_mtime_ns
    again = _sweep(tmp_path, seeds=[3, 4], resume=True)
    (r3, r4) = again.runs
    assert r3.reused == str(path) and path.stat().st_mtime_ns == stamp            # not trained, not rewritten
    assert (r3.accuracy, r3.f1) == (first.runs[0].accuracy, first.runs[0].f1)
    assert r4.reused is None and seed_checkpoint_path(tmp_path, "tiny", "raw-only", 4).is_file()


def test_a_seed_checkpoint_of_another_training_is_refused_before_any_work(tmp_path):
    _sweep(tmp_path, seeds=[3])
    other = {"raw-only": recipe_for("raw-only", "tiny", epochs=2)}
    with pytest.raises(BadInput, match="trained otherwise.*would overwrite it"):
        _sweep(tmp_path, seeds=[5, 3], resume=True, recipes=other)
    assert not seed_checkpoint_path(tmp_path, "tiny", "raw-only", 5).exists()


def test_the_default_checkpoint_of_the_same_seed_counts_and_its_held_out_side_is_evaluated(tmp_path):
    default = default_checkpoint_path("tiny", "raw-only", tmp_path)
    _, meta = train_model("raw-only", "tiny", recipe=ONE_EPOCH["raw-only"], data=DATA, seed=42, out=default,
                          progress=False, evaluate_test=False)
    assert "accuracy" not in meta["metrics"]                                    # what `run` writes
    sweep = _sweep(tmp_path, seeds=[42], resume=True, write_default=False)
    (run,) = sweep.runs
    assert run.reused == str(default) and run.n_test == 64 and 0.0 <= run.accuracy <= 1.0
    assert "accuracy" not in load_checkpoint(default)[1]["metrics"]             # the run's checkpoint untouched


def test_same_training_compares_recipe_seed_and_data():
    r = recipe_for("raw-only", "tiny").to_dict()
    ti = {"seed": 1, "recipe": r, "data_spec": {"n_train": 96}, "data": "synthetic"}
    assert same_training(ti, recipe=r, seed=1, data_spec={"n_train": 96}, source="synthetic")
    assert not same_training(ti, recipe=r, seed=2, data_spec={"n_train": 96}, source="synthetic")
    assert not same_training(ti, recipe={**r, "epochs": 3}, seed=1, data_spec={"n_train": 96}, source="synthetic")
    assert not same_training(ti, recipe=r, seed=1, data_spec={"n_train": 97}, source="synthetic")
    assert not same_training(None, recipe=r, seed=1, data_spec=None, source="synthetic")


def test_runs_side_by_side_give_what_they_would_in_process(tmp_path, monkeypatch):
    monkeypatch.setattr("drift_edge.hostinfo.core_counts", lambda: {"cores_usable": 2, "cores_logical": 2,
                                                                    "cores_physical": 2})
    sweep = _sweep(tmp_path, seeds=[3, 4], jobs=2)
    assert [(r.arch, r.seed) for r in sweep.runs] == [("raw-only", 3), ("raw-only", 4)]
    for r in sweep.runs:
        _, meta = load_checkpoint(r.checkpoint)
        assert meta["train_info"]["seed"] == r.seed and meta["metrics"]["accuracy"] == r.accuracy
    assert list(sweep.models) == ["raw-only"]
    assert load_checkpoint(default_checkpoint_path("tiny", "raw-only", tmp_path))[1]["train_info"]["seed"] == 3
    nowhere = seed_sweep("tiny", archs=["raw-only"], data=DATA, recipes=ONE_EPOCH, seeds=[3, 4], jobs=2,
                         progress=False)
    assert [r.accuracy for r in nowhere.runs] == [r.accuracy for r in sweep.runs]   # same seed, same run
    assert all(r.checkpoint is None for r in nowhere.runs) and list(nowhere.models) == ["raw-only"]
