"""The splits: exact paper proportions, held-out sets, and nesting (no captioner evaluated on its CAM's training).

Checked on synthetic episode lists of a realistic size (8000 episodes, 5317
captioned, as the default preset) and on the session's tiny real dataset.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bila_sim.data.shards import DatasetDir, DatasetError, ShardReader
from bila_sim.data.splits import COLLISION_ONLY, PARTS, PIPELINES, EpisodeInfo, leaks, make_splits
from bila_sim.data.validate import _check_splits

ROOMS = ("kitchen", "sunroom", "office", "bedroom", "living_room")
DESTINATIONS = ("desk", "two_board_shelf", "dining_table", "side_table")
OBSTACLES = ("vase", "alarm_clock", "apple", "book", "white_cup", "teapot", "lemon", "candle")
HELD = ("alarm_clock", "vase")


def synthetic(n: int, seed: int, collision_rate: float = 0.72) -> list[EpisodeInfo]:
    """``n`` episodes with random rooms, destinations, obstacles and collisions."""
    rng = np.random.default_rng(seed)
    return [EpisodeInfo(i, bool(rng.random() < collision_rate), str(rng.choice(ROOMS)), str(rng.choice(DESTINATIONS)),
                        tuple(str(o) for o in rng.choice(OBSTACLES, int(rng.integers(1, 5)), replace=False)))
            for i in range(n)]


def assert_nested(splits: dict[str, dict[str, list[int]]]) -> None:
    """Every pipeline's captioning parts lie in its CAM's parts; no captioning val/test episode is CAM training."""
    assert leaks(splits) == []
    for caption, cam in PIPELINES.items():
        evaluated = set(splits[caption]["val"]) | set(splits[caption]["test"])
        assert not evaluated & set(splits[cam]["train"]), (caption, cam)
        for part in PARTS:
            assert set(splits[caption][part]) <= set(splits[cam][part]), (caption, cam, part)


def assert_disjoint(splits: dict[str, dict[str, list[int]]]) -> None:
    for name, parts in splits.items():
        members = [set(parts[p]) for p in PARTS]
        assert sum(map(len, members)) == len(set().union(*members)), name


@pytest.fixture(scope="module")
def big() -> tuple[list[EpisodeInfo], dict[str, dict[str, list[int]]]]:
    episodes = synthetic(8000, 1)
    return episodes, make_splits(episodes, 0, 5317, "sunroom", HELD)


def test_caption_has_the_papers_exact_totals_and_nests_in_cam(big):
    episodes, splits = big
    assert [len(splits["caption"][p]) for p in PARTS] == [4186, 474, 657]
    colliding = [e.index for e in episodes if e.collision][:5317]
    assert sorted(i for p in PARTS for i in splits["caption"][p]) == colliding
    assert sorted(i for p in PARTS for i in splits["cam"][p]) == list(range(8000))
    for part, expected in zip(PARTS, (8000 * 4186 / 5317, 8000 * 474 / 5317, 8000 * 657 / 5317), strict=True):
        assert abs(len(splits["cam"][part]) - expected) < 1  # the CAM's totals stay proportional
    assert_nested(splits)
    assert_disjoint(splits)


def test_cam_stays_stratified_by_room_destination_and_collision(big):
    episodes, splits = big
    test = set(splits["cam"]["test"])
    for key in sorted({(e.room, e.destination, e.collision) for e in episodes}):
        members = {e.index for e in episodes if (e.room, e.destination, e.collision) == key}
        assert abs(len(members & test) / len(members) - 657 / 5317) < 0.04, key


def test_caption_mixed_holds_safe_episodes_and_the_caption_split(big):
    episodes, splits = big
    mixed, caption = splits["caption_mixed"], splits["caption"]
    safe = {e.index for e in episodes if not e.collision}
    assert all(set(caption[p]) <= set(mixed[p]) for p in PARTS)
    assert set(mixed["test"]) & safe and set(mixed["train"]) & safe
    last = max(i for p in PARTS for i in caption[p])
    assert sorted(i for p in PARTS for i in mixed[p]) == list(range(last + 1))


def test_held_out_room_and_objects_are_whole_test_sets(big):
    episodes, splits = big
    by_index = {e.index: e for e in episodes}
    for cam_name, caption_name in (("cam_unseen_room", "unseen_room"), ("cam_unseen_objects", "unseen_objects")):
        held = (lambda e: e.room == "sunroom") if "room" in cam_name else (lambda e: bool(set(HELD) & set(e.obstacles)))
        assert splits[cam_name]["test"] == [e.index for e in episodes if held(e)]
        for name in (cam_name, caption_name):
            assert not any(held(by_index[i]) for p in ("train", "val") for i in splits[name][p])
        assert all(held(by_index[i]) for i in splits[caption_name]["test"])
        train, val = len(splits[caption_name]["train"]), len(splits[caption_name]["val"])
        assert abs(train / (train + val) - 4186 / 4660) < 1e-3
    for name in COLLISION_ONLY:
        assert all(by_index[i].collision for p in PARTS for i in splits[name][p])


@pytest.mark.parametrize("n, seed", [(30, 0), (61, 3), (400, 5), (2000, 9)])
def test_nesting_holds_for_any_size(n, seed):
    episodes = synthetic(n, seed, collision_rate=0.6)
    captioned = sum(e.collision for e in episodes) * 3 // 4
    for count in (captioned, None):
        splits = make_splits(episodes, seed, count, "sunroom", HELD)
        assert_nested(splits)
        assert_disjoint(splits)
        assert sorted(i for p in PARTS for i in splits["cam"][p]) == list(range(n))


def test_same_seed_same_splits_another_seed_others(big):
    episodes, splits = big
    assert make_splits(episodes, 0, 5317, "sunroom", HELD) == splits
    assert make_splits(episodes, 1, 5317, "sunroom", HELD)["caption"] != splits["caption"]


def test_the_tiny_dataset_is_nested_and_validate_refuses_a_leak(tiny_data: Path):
    data = DatasetDir(tiny_data)
    splits = data.splits()
    assert set(splits) == {*PIPELINES, *PIPELINES.values()}
    assert data.manifest["pipelines"] == PIPELINES
    assert_nested(splits)
    assert_disjoint(splits)
    bad = {name: {p: list(v) for p, v in parts.items()} for name, parts in splits.items()}
    moved = bad["caption"]["test"][0]
    bad["cam"]["test"].remove(moved)
    bad["cam"]["train"].append(moved)
    infos = {}
    for shard in data.manifest["shards"]:
        with ShardReader(tiny_data / shard["file"]) as reader:
            for row, k in enumerate(reader.column("index").tolist()):
                obstacles = tuple(i.name for i in reader.instances(row) if i.role == "obstacle")
                infos[k] = (bool(reader.column("collision")[row]), str(reader.column("room")[row]), obstacles)
    _check_splits(splits, infos, data.manifest["config"]["dataset"])
    with pytest.raises(DatasetError, match=rf"caption/test holds episodes outside cam/test: \[{moved}\]"):
        _check_splits(bad, infos, data.manifest["config"]["dataset"])
