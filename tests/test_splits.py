import numpy as np
import pytest

from drift_edge.data import load_split
from drift_edge.data.splits import stratified_group_split
from drift_edge.models import make_config


def _random_dataset(rng):
    n_groups = int(rng.integers(6, 60))
    n_cls = int(rng.integers(2, 5))
    sizes = rng.integers(1, 15, n_groups)
    glab = rng.integers(0, n_cls, n_groups)
    glab[:n_cls] = np.arange(n_cls)                 # every class present
    groups = np.repeat(np.array([f"g{i}" for i in range(n_groups)]), sizes)
    labels = np.repeat(glab, sizes)
    perm = rng.permutation(len(labels))             # samples in arbitrary order
    return labels[perm], groups[perm]


@pytest.mark.parametrize("dataset_seed", range(12))
@pytest.mark.parametrize("random_state", [42, 0, 7])
def test_no_sequence_on_both_sides(dataset_seed, random_state):
    labels, groups = _random_dataset(np.random.default_rng(dataset_seed))
    tr, te = stratified_group_split(labels, groups, test_size=0.2, random_state=random_state)
    assert len(tr) and len(te)
    assert not set(groups[tr]) & set(groups[te])
    assert np.array_equal(np.sort(np.concatenate([tr, te])), np.arange(len(labels)))
    # stratified: a class with >= 2 sequences has sequences on both sides
    for c in np.unique(labels):
        gs = np.unique(groups[labels == c])
        if len(gs) >= 2:
            assert set(gs) & set(groups[te]) and set(gs) & set(groups[tr])


def test_fraction_determinism_and_random_state():
    labels = np.repeat(np.arange(50) % 2, 8)
    groups = np.repeat(np.arange(50), 8)
    tr, te = stratified_group_split(labels, groups, random_state=42)
    assert len(np.unique(groups[te])) == 10 and len(te) == 80
    tr2, te2 = stratified_group_split(labels, groups, random_state=42)
    assert np.array_equal(te, te2)
    _, te3 = stratified_group_split(labels, groups, random_state=1)
    assert not np.array_equal(te, te3)


def test_split_errors():
    with pytest.raises(ValueError, match="at least 2 sequences"):
        stratified_group_split([0, 1, 0], ["a", "a", "a"])
    with pytest.raises(ValueError, match="labels"):
        stratified_group_split([0, 1], ["a"])
    with pytest.raises(ValueError, match="test_size"):
        stratified_group_split([0, 1], ["a", "b"], test_size=1.5)


@pytest.mark.parametrize("sensor,n", [("rededge-p", 120), ("nir-10", 200), ("rededge-p", 333)])
def test_synthetic_splits_are_sequence_disjoint(sensor, n):
    cfg = make_config("raw-only", "tiny", sensor=sensor)
    _, ytr, a = load_split("synthetic", cfg, "train", n_samples=n, n_test=n // 2)
    _, yte, b = load_split("synthetic", cfg, "test", n_samples=n, n_test=n // 2)
    assert not set(a["sequences"]) & set(b["sequences"])      # sides come from disjoint sessions
    assert (len(ytr), len(yte)) == (n, n // 2) and set(np.unique(yte)) == {0, 1}
