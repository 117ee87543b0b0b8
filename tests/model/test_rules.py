"""The rules of the base rates: the swept volume's geometry, back-projection on real episodes, the crops
and classifier of perceived names, and the hard split's reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bila_model.experiments.perceived import CROP, Crops, cam_type_names, obstacle_crop, train_classifier
from bila_model.experiments.rules import RuleView, hard_reasons, overlap_obstacle, read_rules
from bila_model.experiments.swept import MIN_POINTS, SweptResult, box_corners, scene_points, swept_inside
from bila_model.inputs import OBSTACLE_TYPES
from bila_sim import FIRST_OBSTACLE_ID, ConfigError, DatasetDir, Outcome, get_destination


def test_the_box_is_turned_by_the_yaw_and_lifted_off_the_placement():
    corners = box_corners((0.1, 0.2, 0.3), np.array([1.0, 2.0, 0.5, math.pi / 2]), 0.01)
    assert corners[:, 0].min() == pytest.approx(0.9) and corners[:, 0].max() == pytest.approx(1.1)
    assert corners[:, 1].min() == pytest.approx(1.95) and corners[:, 1].max() == pytest.approx(2.05)
    assert sorted(set(np.round(corners[:, 2], 6))) == [0.51, 0.81]


def test_the_swept_volume_from_above_and_from_the_front():
    corners = box_corners((0.1, 0.1, 0.1), np.zeros(4), 0.0)
    down = swept_inside(np.array([[0, 0, 0.5], [0, 0, 1.05], [0.06, 0, 0.5], [0, 0, -0.01]]), corners,
                        np.array([0.0, 0.0, -1.0]))
    assert down.tolist() == [True, True, False, False]
    assert swept_inside(np.array([[0.06, 0, 0.5]]), corners, np.array([0.0, 0.0, -1.0]), margin=0.02).tolist() == [True]
    front = swept_inside(np.array([[0, -0.5, 0.05], [0, 0.2, 0.05], [0, -0.5, 0.2]]), corners,
                         np.array([0.0, 1.0, 0.0]))
    assert front.tolist() == [True, False, False]


def test_back_projection_of_a_synthetic_camera():
    depth = np.full((4, 4), 2.0, np.float32)
    depth[3, 3] = np.inf
    k = np.array([[100.0, 0, 2], [0, 100.0, 2], [0, 0, 1]])
    shift = np.eye(4)
    shift[:3, 3] = (1.0, 0.0, 0.0)
    points, ids = scene_points(depth, np.arange(16, dtype=np.uint8).reshape(4, 4), k, shift)
    assert len(points) == 15 and 15 not in ids  # the pixel with no depth is left out
    assert points[0] == pytest.approx([1.0 + (0.5 - 2) / 100 * 2, (0.5 - 2) / 100 * 2, 2.0])


def test_back_projected_tops_lie_at_the_placement_height(tiny_data):
    data = DatasetDir(tiny_data)
    checked = 0
    for k in data.splits()["cam"]["train"][:6]:
        r = data.record(k)
        if get_destination(r.destination).approach != "above":
            continue
        points, ids = scene_points(r.depth, r.segmentation, r.head_intrinsics, r.head_extrinsics)
        near = (ids == 1) & (np.hypot(*(points[:, :2] - r.placement[:2]).T) < 0.05)
        assert np.median(points[near, 2]) == pytest.approx(r.placement[2], abs=0.005)
        checked += 1
    assert checked


def test_the_rules_of_real_episodes(tiny_data):
    indices = DatasetDir(tiny_data).splits()["caption_mixed"]["test"]
    views = read_rules(tiny_data, indices, progress=False)
    assert sorted(views) == sorted(indices)
    for view in views.values():
        obstacles = {i for i in view.names if i >= FIRST_OBSTACLE_ID}
        assert set(view.swept.met) <= obstacles and set(view.overlap) <= obstacles
        assert view.swept.first == (view.swept.met[0] if view.swept.met else None)
        assert set(view.swept.met) == {i for i, n in view.swept.points.items() if n >= MIN_POINTS}
        if view.overlap_first is None:
            assert view.crop is None and not view.overlap_touched
        else:
            assert view.overlap_first in view.overlap_touched
            assert view.crop is not None and view.crop.shape == (4, CROP, CROP)


def test_the_overlap_rule_picks_the_obstacle_under_most_of_the_placement_map():
    segmentation = np.zeros((8, 8), np.int32)
    segmentation[:4, :4], segmentation[4:, 4:] = 5, 6
    placement = np.zeros((8, 8), np.uint8)
    placement[3:6, 3:6] = 200  # one pixel of 5, four of 6
    assert overlap_obstacle(placement, segmentation, {5: "apple", 6: "book"}) == "book"
    assert overlap_obstacle(np.zeros_like(placement), segmentation, {5: "apple", 6: "book"}) is None


def test_why_an_episode_is_hard():
    hit = [Outcome("hit", 4, 5, 10, -1, -1)]
    view = RuleView(0, "low", {5: 10.0, 6: 0.0}, SweptResult((6,), {6: 5}), {5: "book", 6: "apple"}, None)
    assert hard_reasons(view, hit, 0.5) == ["mode_prior", "swept", "uncertain"]
    right = RuleView(0, "high", {5: 10.0}, SweptResult((5,), {5: 5}), {5: "book"}, None)
    assert hard_reasons(right, hit, 1.0) == [] and hard_reasons(right, hit, None) == []
    assert hard_reasons(right, [], 0.0) == ["mode_prior", "overlap", "swept"]  # all three say it collides


def test_a_crop_is_square_around_the_box_with_the_mask():
    rgb = np.full((20, 20, 3), 100, np.uint8)
    segmentation = np.zeros((20, 20), np.uint8)
    segmentation[0:6, 0:4] = 7
    crop = obstacle_crop(rgb, segmentation, 7, (0.0, 0.0, 4.0, 6.0))
    assert crop.shape == (4, CROP, CROP) and crop.dtype == np.uint8
    assert crop[3].max() == 255 and crop[3, -1, -1] == 0
    assert crop[0, 0, 0] == 0  # the square leaves the image at the top left: zeros there


def _colour_crops(n: int, rng: np.random.Generator) -> Crops:
    images = np.zeros((n, 4, CROP, CROP), np.uint8)
    names = []
    for i in range(n):
        red = i % 2 == 0
        images[i, 0 if red else 2] = rng.integers(150, 255)
        images[i, 3, 8:24, 8:24] = 255
        names.append("apple" if red else "book")
    return Crops(images, np.arange(n), np.full(n, 5), names)


def test_the_crop_classifier_learns_deterministically():
    crops = _colour_crops(64, np.random.default_rng(0))
    a, b = train_classifier(crops, epochs=3, progress=False), train_classifier(crops, epochs=3, progress=False)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
    assert a.names(crops.images) == crops.names
    with pytest.raises(ConfigError, match="at least 2 types"):
        train_classifier(Crops(crops.images[:2:2], np.arange(1), np.full(1, 5), ["apple"]), progress=False)


def test_the_cam_type_head_names_the_picked_obstacles(tiny_data, tiny_cam):
    indices = DatasetDir(tiny_data).splits()["cam"]["test"]
    views = read_rules(tiny_data, indices, progress=False)
    picked = {k: v.overlap_first for k, v in views.items() if v.overlap_first is not None}
    names = cam_type_names(tiny_cam, tiny_data, picked)
    assert set(names) == set(picked) and all(n is None or n in OBSTACLE_TYPES for n in names.values())
