"""Sequence-level (group) stratified splits, numpy only.

Every sequence (consecutive frames of one oil-addition stage, one capture session) goes
wholly to one side, so temporally correlated frames never straddle train and test. Groups
are stratified by their majority label: within each class the groups are shuffled with
``RandomState(random_state)`` and the first ``round(test_size * n_groups)`` of them (at
least one when the class has two or more groups) go to the test side.
"""
from __future__ import annotations

import numpy as np

from ..errors import BadInput


def group_labels(labels, groups) -> tuple[np.ndarray, np.ndarray]:
    """Unique groups (sorted) and each group's majority label."""
    labels = np.asarray(labels)
    groups = np.asarray(groups)
    uniq, inv = np.unique(groups, return_inverse=True)
    n_cls = int(labels.max()) + 1 if labels.size else 0
    counts = np.zeros((uniq.size, max(n_cls, 1)), np.int64)
    np.add.at(counts, (inv, labels), 1)
    return uniq, counts.argmax(1)


def stratified_group_split(labels, groups, test_size: float = 0.2, random_state: int = 42):
    """Return ``(train_idx, test_idx)`` (sorted sample indices) with no group on both sides."""
    labels = np.asarray(labels)
    groups = np.asarray(groups)
    if labels.ndim != 1 or groups.ndim != 1:
        raise BadInput(f"labels and group ids must be 1-D (one per sample), got shapes {list(labels.shape)} "
                       f"and {list(groups.shape)}")
    if labels.size and (not np.issubdtype(labels.dtype, np.integer) or labels.min() < 0):
        raise BadInput("labels must be non-negative integer class indices")
    labels = labels.astype(np.int64)
    if labels.shape[0] != groups.shape[0]:
        raise BadInput(f"{labels.shape[0]} labels but {groups.shape[0]} group ids")
    if not 0.0 < test_size < 1.0:
        raise BadInput(f"test_size must be in (0, 1), got {test_size}")
    uniq, glab = group_labels(labels, groups)
    if uniq.size < 2:
        raise BadInput(f"a sequence-level split needs at least 2 sequences, got {uniq.size}")
    rs = np.random.RandomState(random_state)
    test_groups = []
    for c in np.unique(glab):
        members = uniq[glab == c]
        members = members[rs.permutation(members.size)]
        k = int(round(test_size * members.size))
        if members.size >= 2:
            k = min(max(k, 1), members.size - 1)
        test_groups.extend(members[:k].tolist())
    is_test = np.isin(groups, np.asarray(test_groups, dtype=groups.dtype))
    if is_test.all() or not is_test.any():
        raise BadInput("split left one side empty; provide more sequences")
    return np.flatnonzero(~is_test), np.flatnonzero(is_test)
