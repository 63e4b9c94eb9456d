"""drift-edge run trains its missing checkpoints side by side (drift_edge.pretrain), and the
robustness study evaluates variants side by side; neither changes what is computed."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from drift_edge.errors import BadInput
from drift_edge.pretrain import ensure_checkpoints
from drift_edge.train import default_checkpoint_path


def fake_train(preset, arch, root, data, threads, recipe=None, progress=False):
    """Stands in for a training process: records who trained what, with how many threads."""
    import torch
    torch.set_num_threads(threads)
    if arch == "broken":
        raise BadInput("broken: cannot be trained")
    path = Path(default_checkpoint_path(preset, arch, root))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"pid": os.getpid(), "threads": torch.get_num_threads(), "data": data,
                                "recipe": recipe}))
    return arch, str(path), 0.0


def test_missing_checkpoints_train_in_separate_processes_sharing_the_cores(tmp_path, monkeypatch):
    monkeypatch.setattr("drift_edge.hostinfo.core_counts", lambda: {"cores_usable": 2, "cores_logical": 2,
                                                                    "cores_physical": 2})
    kept = Path(default_checkpoint_path("tiny", "drift", tmp_path))
    kept.parent.mkdir(parents=True)
    kept.write_text("already trained")
    paths = ensure_checkpoints("tiny", ["raw-only", "ratio-only", "drift"], root=tmp_path, progress=False,
                               train=fake_train)
    assert kept.read_text() == "already trained"            # an existing checkpoint is never retrained
    made = [json.loads(paths[a].read_text()) for a in ("raw-only", "ratio-only")]
    assert all(m["threads"] == 1 and m["data"] == "synthetic" for m in made)
    assert os.getpid() not in {m["pid"] for m in made}


def test_the_recipe_asked_reaches_every_training_process(tmp_path, monkeypatch):
    monkeypatch.setattr("drift_edge.hostinfo.core_counts", lambda: {"cores_usable": 2, "cores_logical": 2,
                                                                    "cores_physical": 2})
    paths = ensure_checkpoints("edge", ["raw-only", "drift"], root=tmp_path, progress=False, train=fake_train,
                               recipe="paper")
    assert {json.loads(p.read_text())["recipe"] for p in paths.values()} == {"paper"}


def test_longest_training_starts_first():
    from drift_edge.pretrain import TRAIN_COST
    order = sorted(["raw-only", "drift", "ratio-only", "concat-fusion"], key=lambda a: -TRAIN_COST[a])
    assert order[:2] == ["drift", "concat-fusion"]


def test_an_error_in_one_training_process_reaches_the_caller(tmp_path, monkeypatch):
    monkeypatch.setattr("drift_edge.hostinfo.core_counts", lambda: {"cores_usable": 2, "cores_logical": 2,
                                                                    "cores_physical": 2})
    with pytest.raises(BadInput, match="broken: cannot be trained"):
        ensure_checkpoints("tiny", ["raw-only", "broken"], root=tmp_path, progress=False, train=fake_train)


def test_robustness_predictions_do_not_depend_on_how_many_run_at_once():
    from drift_edge.robustness.run import _predict_all

    class V:
        def __init__(self, i):
            self.key, self.name, self.status = ("a", f"rt{i}", "fp32"), f"v{i}", "ok"

    def loader(v):
        k = int(v.name[1:]) + 1
        return lambda x: np.stack([x.reshape(len(x), -1).sum(1) * k, -x.reshape(len(x), -1).mean(1)], 1)

    variants = [V(i) for i in range(5)]
    xs = [np.random.default_rng(i).normal(size=(40, 2, 3, 3)).astype(np.float32) for i in range(3)]
    one = _predict_all(variants, xs, 16, loader, 1, False, "")
    two = _predict_all(variants, xs, 16, loader, 2, False, "")
    assert list(one) == list(two) == [v.key for v in variants]
    assert all(np.array_equal(a, b) for k in one for a, b in zip(one[k], two[k]))
