import numpy as np
import pytest

from drift_edge.metrics import accuracy, confusion_matrix, logit_cosine, macro_f1
from drift_edge.retention import retention


def test_confusion_and_accuracy():
    y, p = [0, 0, 1, 1, 1], [0, 1, 1, 1, 0]
    assert confusion_matrix(y, p, 2).tolist() == [[1, 1], [1, 2]]
    assert accuracy(y, p) == pytest.approx(0.6)
    # F1 class0 = 2*1/(2+1+1)=0.5, class1 = 4/(4+1+1)=2/3
    assert macro_f1(y, p, 2) == pytest.approx((0.5 + 2 / 3) / 2)
    with pytest.raises(ValueError):
        accuracy([], [])


def test_retention_follows_predictions():
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(50, 2))
    y = ref.argmax(1)
    same = retention(ref, ref * 2.0, y, 2)
    assert same["accuracy"] == 1.0 and same["accuracy_delta"] == 0.0
    assert same["top1_agreement"] == 1.0 and same["logit_cosine"] == pytest.approx(1.0)
    flipped = retention(ref, -ref, y, 2)
    assert flipped["accuracy"] == 0.0 and flipped["accuracy_delta"] == -1.0
    assert flipped["top1_agreement"] == 0.0 and logit_cosine(ref, -ref) == pytest.approx(-1.0)


def test_retention_keeps_its_keys_and_agrees_with_the_paired_statistics():
    from drift_edge.retention import compare
    rng = np.random.default_rng(1)
    ref = rng.normal(size=(200, 3))
    var = ref + rng.normal(scale=0.3, size=ref.shape)
    y = rng.integers(0, 3, 200)
    r = retention(ref, var, y, 3)
    assert set(r) == {"accuracy", "f1", "accuracy_delta", "top1_agreement", "logit_cosine", "n_samples", "stats"}
    full = compare(ref, var, y, 3)
    assert r["accuracy"] == pytest.approx(accuracy(y, var.argmax(1)))
    assert r["accuracy_delta"] == pytest.approx(accuracy(y, var.argmax(1)) - accuracy(y, ref.argmax(1)))
    assert r["accuracy_delta"] == pytest.approx((full.c - full.b) / 200)
    assert r["f1"] == pytest.approx(macro_f1(y, var.argmax(1), 3)) and r["n_samples"] == 200
