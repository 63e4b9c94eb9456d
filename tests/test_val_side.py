"""A validation side generated apart from the training side (edge): its own sessions, nested and
reproducible like the other sides, the whole training side trains, and validation carved from the
training side stays what tiny and paper (and every spec written before) use."""
from __future__ import annotations

import numpy as np
import pytest

from drift_edge.cli import main
from drift_edge.data import DEFAULT_VAL_SIZES, check_spec, synthetic, synthetic_spec
from drift_edge.errors import BadInput
from drift_edge.models import make_config
from drift_edge.train import TrainData, prepare


def test_validation_side_has_sessions_of_its_own_and_leaves_the_other_sides_alone():
    sp = synthetic.generate_split("rededge-p", 96, 48, (16, 16), seed=3, n_val=72)
    assert (len(sp.train_idx), len(sp.val_idx), len(sp.test_idx)) == (96, 72, 48)
    assert sp.val_idx[0] == 96 and sp.test_idx[0] == 168          # contiguous: train, val, test
    assert {q.split("/")[0] for q in sp.sequences[sp.val_idx]} == {"val"}
    assert np.bincount(sp.y[sp.val_idx]).tolist() == [36, 36]
    # disjoint sequence ids, and the random stream of each side is its own
    assert not set(sp.sequences[sp.val_idx]) & set(sp.sequences[sp.train_idx])
    assert not np.allclose(sp.x[sp.val_idx][:48], sp.x[sp.test_idx])
    plain = synthetic.generate_split("rededge-p", 96, 48, (16, 16), seed=3)
    assert np.array_equal(plain.x[plain.train_idx], sp.x[sp.train_idx])
    assert np.array_equal(plain.x[plain.test_idx], sp.x[sp.test_idx])
    assert sp.spec == {**plain.spec, "n_val": 72} and "n_val" not in plain.spec
    assert np.array_equal(synthetic.regenerate(sp.spec).x, sp.x)
    smaller = synthetic.generate_split("rededge-p", 96, 48, (16, 16), seed=3, n_val=24)
    assert np.array_equal(smaller.x[smaller.val_idx], sp.x[sp.val_idx][:24])


def test_train_only_keeps_the_validation_side_training_needs():
    sp = synthetic.generate_split("rededge-p", 48, 48, (16, 16), seed=1, n_val=24, train_only=True)
    assert (len(sp.train_idx), len(sp.val_idx), len(sp.test_idx)) == (48, 24, 0) and sp.x.shape[0] == 72
    with pytest.raises(BadInput, match="n_val"):
        synthetic.generate_split("rededge-p", 48, 48, (16, 16), n_val=-1)


def test_edge_has_a_validation_side_tiny_and_paper_carve_theirs():
    assert synthetic_spec(make_config("drift", "edge"))["n_val"] == DEFAULT_VAL_SIZES["edge"] >= 200
    for preset in ("tiny", "paper"):
        assert "n_val" not in synthetic_spec(make_config("drift", preset))
    assert "n_val" not in synthetic_spec(make_config("drift", "edge"), n_val=0)


@pytest.mark.parametrize("bad", [0, -3, True, 1.5])
def test_a_spec_with_a_bad_validation_size_is_refused(bad):
    spec = {**synthetic_spec(make_config("drift", "tiny")), "n_val": bad}
    with pytest.raises(BadInput, match="n_val"):
        check_spec(spec)


def test_with_a_validation_side_the_whole_training_side_trains():
    cfg = make_config("raw-only", "tiny")
    own = prepare(TrainData(n_samples=96, n_test=48, n_val=48), cfg)
    assert own.fit.tolist() == list(range(96)) and own.val.tolist() == list(range(96, 144))
    assert own.test.tolist() == list(range(144, 192)) and own.spec["n_val"] == 48
    carved = prepare(TrainData(n_samples=96, n_test=48, n_val=0), cfg)
    assert len(carved.fit) + len(carved.val) == 96 and "n_val" not in carved.spec
    assert set(carved.val) < set(range(96))


def test_a_bad_validation_size_on_the_command_line_exits_2_before_any_work(tmp_path, capsys):
    assert main(["train", "--preset", "tiny", "--arch", "raw-only", "--n-val", "-1",
                 "--out", str(tmp_path / "ck"), "--no-progress"]) == 2
    assert "--n-val" in capsys.readouterr().err and not (tmp_path / "ck").exists()


def test_the_validation_split_export_controls_int8_on_is_the_one_training_validated_on():
    """``load_split(..., "val")``: the side of its own where there is one, else exactly the split
    training carved; never a sample of the held-out side (accuracy control must not see it)."""
    from drift_edge.data import load_split
    cfg = make_config("raw-only", "tiny")
    for n_val in (48, 0):
        d = TrainData(n_samples=96, n_test=48, n_val=n_val)
        prep = prepare(d, cfg)
        x, y, info = load_split("synthetic", cfg, "val", spec=prep.spec)
        assert np.array_equal(np.asarray(x), np.asarray(prep.x[prep.val])) and np.array_equal(y, prep.y[prep.val])
        held_out = set(load_split("synthetic", cfg, "test", spec=prep.spec)[2]["sequences"])
        assert not set(info["sequences"]) & held_out
    with pytest.raises(BadInput, match="'val'"):
        load_split("synthetic", cfg, "validation")
