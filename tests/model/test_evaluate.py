"""bila_model.evaluate: the CAM's AUROC (scikit-learn's, checked against the rank-sum formula) and the
collided-object mask its attention metric is measured on."""

import numpy as np
import pytest

from bila_model.data import load_arrays
from bila_model.evaluate import _auroc, collided_mask
from bila_sim import DatasetDir, touched_obstacles


def rank_sum_auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """The Mann-Whitney rank-sum formula, tied scores sharing their mean rank."""
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    ranks[order] = np.arange(1, len(scores) + 1)
    for value in np.unique(scores):
        ranks[scores == value] = ranks[scores == value].mean()
    pos, neg = labels.sum(), (~labels).sum()
    return float((ranks[labels].sum() - pos * (pos + 1) / 2) / (pos * neg))


def pairwise_auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """P(a positive outscores a negative), a tie counting one half."""
    pos, neg = scores[labels], scores[~labels]
    return float(((pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()) / (len(pos) * len(neg)))


def test_auroc_agrees_with_the_rank_sum_formula_with_ties():
    scores = np.array([0.1, 0.4, 0.4, 0.35, 0.8, 0.4, 0.1, 0.9, 0.35])
    labels = np.array([0, 0, 1, 1, 1, 0, 1, 1, 0], bool)
    expected = rank_sum_auroc(scores, labels)
    assert expected == pytest.approx(pairwise_auroc(scores, labels))
    assert expected == pytest.approx(0.65)  # 13 of the 20 positive-negative pairs, ties counting halves
    assert _auroc(scores, labels) == pytest.approx(expected, abs=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        scores = rng.integers(0, 5, 40) / 4  # many ties
        labels = rng.random(40) < 0.4
        assert _auroc(scores, labels) == pytest.approx(rank_sum_auroc(scores, labels), abs=1e-12)


def test_auroc_is_nan_with_one_class():
    scores = np.array([0.2, 0.7, 0.5])
    assert np.isnan(_auroc(scores, np.ones(3, bool)))
    assert np.isnan(_auroc(scores, np.zeros(3, bool)))
    assert _auroc(scores, np.array([False, True, False])) == 1.0


def test_collided_mask_covers_the_touched_obstacles(tiny_data):
    data = DatasetDir(tiny_data)
    indices = sorted(data.splits()["caption"]["train"])
    arrays = load_arrays(tiny_data, indices, progress=False)
    checked = 0
    for row, k in enumerate(arrays.index.tolist()):
        touched = touched_obstacles(arrays.outcomes[k])
        mask = collided_mask(arrays, row, 14)
        seg = arrays.segmentation[row]
        assert mask.shape == (14, 14) and mask.min() >= 0.0 and mask.max() <= 1.0
        expected = np.isin(seg, list(touched)).reshape(14, 8, 14, 8).mean(axis=(1, 3))
        assert np.allclose(mask, expected)
        checked += bool(touched) and mask.sum() > 0
    assert checked >= 1  # some caption-split (colliding) episode shows a touched obstacle
