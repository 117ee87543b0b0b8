"""bila_model.evaluate and the CAM's supervision: the AUROC (scikit-learn's, checked against the rank-sum
formula), the map density, and the touched-object targets and geometric cues of `bila_model.inputs`."""

import numpy as np
import pytest

from bila_model.evaluate import auroc, f1_score, map_density
from bila_model.inputs import OBSTACLE_TYPES, cam_targets, image_batch, load_arrays, touched_mask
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
    assert auroc(scores, labels) == pytest.approx(expected, abs=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        scores = rng.integers(0, 5, 40) / 4  # many ties
        labels = rng.random(40) < 0.4
        assert auroc(scores, labels) == pytest.approx(rank_sum_auroc(scores, labels), abs=1e-12)


def test_auroc_is_nan_with_one_class():
    scores = np.array([0.2, 0.7, 0.5])
    assert np.isnan(auroc(scores, np.ones(3, bool)))
    assert np.isnan(auroc(scores, np.zeros(3, bool)))
    assert auroc(scores, np.array([False, True, False])) == 1.0


def test_the_cam_targets_are_the_touched_obstacles_their_pixels_and_their_types(tiny_data):
    data = DatasetDir(tiny_data)
    indices = sorted(data.splits()["cam"]["train"])
    arrays = load_arrays(tiny_data, indices, progress=False)
    rows = np.arange(len(indices))
    targets = cam_targets(arrays, rows)
    checked = 0
    for row, k in enumerate(arrays.index.tolist()):
        touched = touched_obstacles(arrays.outcomes[k])
        mask = touched_mask(arrays, row)
        seg = arrays.segmentation[row]
        assert mask.shape == (14, 14) and mask.min() >= 0.0 and mask.max() <= 1.0
        expected = np.isin(seg, list(touched)).reshape(14, 8, 14, 8).mean(axis=(1, 3))
        assert np.allclose(mask, expected) and np.allclose(targets["mask"][row].numpy(), expected)
        for slot in range(arrays.obstacle_ids.shape[1]):
            inst = int(arrays.obstacle_ids[row, slot])
            if arrays.box_mask[row, slot]:
                assert OBSTACLE_TYPES[int(targets["type"][row, slot])] == arrays.names[k][inst]
                assert bool(targets["touched"][row, slot]) == (inst in touched)
            else:  # an obstacle out of view is no target of the obstacle heads
                assert targets["type"][row, slot] == -1 and targets["touched"][row, slot] == 0
        checked += bool(touched) and mask.sum() > 0
        assert not arrays.collision[row] or touched or mask.sum() == 0
    assert checked >= 1  # some colliding episode shows a touched obstacle
    assert targets["label"].tolist() == arrays.collision.astype(float).tolist()


def test_the_geometric_cues_are_the_placement_map_on_each_obstacle(tiny_data):
    indices = sorted(DatasetDir(tiny_data).splits()["cam"]["train"])
    arrays = load_arrays(tiny_data, indices, progress=False)
    cues = image_batch(arrays, np.arange(len(indices)))["cues"].numpy()
    for row in range(len(indices)):
        placement = arrays.placement[row, 0].astype(np.float64)
        for slot in np.flatnonzero(arrays.box_mask[row]):
            pixels = arrays.segmentation[row] == arrays.obstacle_ids[row, slot]
            x1, y1 = np.floor(arrays.boxes[row, slot, :2]).astype(int)
            x2, y2 = np.ceil(arrays.boxes[row, slot, 2:]).astype(int)
            total = max(placement.sum(), 1e-9)
            assert cues[row, slot, 0] == pytest.approx(placement[pixels].sum() / total, abs=1e-6)
            assert cues[row, slot, 1] == pytest.approx(placement[y1:y2, x1:x2].sum() / total, abs=1e-6)
            w, h = (arrays.boxes[row, slot, 2:] - arrays.boxes[row, slot, :2]) / 2
            near = arrays.boxes[row, slot] + [-w, -h, w, h]
            nx1, ny1 = np.clip(np.floor(near[:2]).astype(int), 0, 112)
            nx2, ny2 = np.clip(np.ceil(near[2:]).astype(int), 0, 112)
            assert cues[row, slot, 2] == pytest.approx(placement[ny1:ny2, nx1:nx2].sum() / total, abs=1e-6)
            assert cues[row, slot, 3] == pytest.approx(pixels.mean(), abs=1e-6)
            metres = arrays.rgbd[row, 3].astype(np.float64) / 255 * 3.0
            under = (placement * metres).sum() / total if placement.any() else 3.0
            assert cues[row, slot, 4] == pytest.approx(metres[pixels].mean() - under if pixels.any() else 0.0, abs=1e-5)
            assert cues[row, slot, 0] <= cues[row, slot, 1] + 1e-6 <= cues[row, slot, 2] + 2e-6  # pixels in box in near
        assert not cues[row][~arrays.box_mask[row]].any()


def test_map_density_is_the_mean_on_the_mask_over_the_image_mean():
    attention = np.zeros((14, 14))
    attention[2:4, 2:4] = 1.0
    mask = np.zeros((14, 14))
    mask[2:4, 2:4] = 1.0
    assert map_density(attention, mask) == pytest.approx(196 / 4)  # all its mass on 4 of 196 cells
    assert map_density(np.ones((14, 14)), mask) == pytest.approx(1.0)  # no preference
    assert np.isnan(map_density(attention, np.zeros((14, 14))))


def test_f1_score():
    pred = np.array([1, 1, 0, 0, 1], bool)
    truth = np.array([1, 0, 1, 0, 1], bool)
    assert f1_score(pred, truth) == pytest.approx(2 * 2 / (2 * 2 + 1 + 1))
    assert f1_score(np.zeros(3, bool), np.zeros(3, bool)) == 1.0
