"""bila_model.inputs: one preprocessing path for stored and live episodes, and the arrays (and their cache)
a dataset's episodes become."""

import shutil

import numpy as np
import pytest

from bila_model import inputs as model_inputs
from bila_model.inputs import IMAGE_SIZE, MAX_OBSTACLES, episode_inputs, load_arrays, record_inputs
from bila_sim import DatasetDir, Outcome, episode_rng, instance_boxes, sample_scene
from bila_sim.config import config_from_dict
from bila_sim.data.schema import DEPTH_SCALE


def test_a_stored_episode_and_its_live_scene_give_the_same_model_inputs(tiny_data):
    """The episode's scene rebuilt from (seed, index) and observed live, as the CAM provider and live
    captioning see it, gives the inputs its stored record gives (up to depth stored in millimetres)."""
    data = DatasetDir(tiny_data)
    k = data.splits()["caption"]["train"][0]
    record = data.record(k)
    scene = sample_scene(episode_rng(data.seed, k), config_from_dict(data.manifest["config"]).scene)
    try:
        obs = scene.observe()
        boxes = instance_boxes(obs.segmentation)
        obstacles = [(i.id, boxes.get(i.id)) for i in scene.instances if i.role == "obstacle"]
    finally:
        scene.close()
    assert np.array_equal(obs.rgb, record.rgb) and np.array_equal(obs.segmentation, record.segmentation)
    assert np.abs(obs.depth - record.depth).max() <= 0.5 / DEPTH_SCALE + 1e-6  # metres, to the millimetre
    assert [(i.id, i.box) for i in record.obstacles] == obstacles
    live = episode_inputs(obs.rgb, obs.depth, obs.segmentation, obs.target_rgb, obs.target_depth,
                          record.placement_map, obstacles)
    stored = record_inputs(record)
    assert set(live) == set(stored)
    assert stored["rgbd"].shape == (4, IMAGE_SIZE, IMAGE_SIZE) and stored["rgbd"].dtype == np.uint8
    assert stored["boxes"].shape == (MAX_OBSTACLES, 4) and stored["box_mask"].sum() == sum(
        box is not None for _, box in obstacles)
    for name in ("placement", "boxes", "box_mask", "obstacle_ids", "segmentation"):
        assert np.array_equal(live[name], stored[name]), name
    for name in ("rgbd", "target"):
        assert np.array_equal(live[name][:3], stored[name][:3]), name
        assert np.abs(live[name][3].astype(int) - stored[name][3]).max() <= 1, name  # depth / 3 m, as uint8
        assert 10 < stored[name][3].mean() < 245, name  # depth in metres: neither all near nor all far


def test_arrays_hold_outcomes_and_read_back_the_same_from_the_cache(tiny_data, tmp_path, monkeypatch):
    copy = tmp_path / "data"
    shutil.copytree(tiny_data, copy, ignore=shutil.ignore_patterns(".cache"))
    data = DatasetDir(copy)
    indices = sorted(data.splits()["cam"]["train"])
    fresh = load_arrays(copy, indices, progress=False)
    assert list((copy / ".cache").glob("arrays-*.npz"))
    monkeypatch.setattr(model_inputs, "_decode", lambda *args: pytest.fail("decoded again: the cache was not read"))
    cached = load_arrays(copy, indices, progress=False)
    assert sorted(fresh.index.tolist()) == indices
    for name in ("index", "rgbd", "placement", "target", "boxes", "box_mask", "segmentation", "obstacle_ids",
                 "collision"):
        assert np.array_equal(getattr(fresh, name), getattr(cached, name)), name
    assert fresh.outcomes == cached.outcomes and fresh.captions == cached.captions and fresh.names == cached.names
    for row, k in enumerate(fresh.index.tolist()):
        record = data.record(k)
        assert all(isinstance(o, Outcome) for o in cached.outcomes[k])
        assert cached.outcomes[k] == list(record.outcomes) and cached.names[k] == record.names
        assert cached.captions[k] == {"en": record.texts("en"), "ja": record.texts("ja")}
        assert bool(cached.collision[row]) == record.collision
        inputs = record_inputs(record)
        assert np.array_equal(cached.rgbd[row], inputs["rgbd"]) and np.array_equal(cached.boxes[row], inputs["boxes"])
    assert any(cached.outcomes[k] for k in indices)


def test_a_cache_of_more_episodes_serves_a_subset_with_the_arrays_of_decoding_it(tiny_data, tmp_path, monkeypatch):
    """The captioners' splits are read from the CAM's cache of every episode: the same arrays, rows and
    metadata as decoding those episodes alone, without decoding; a cache of another dataset version is
    not read."""
    copy = tmp_path / "data"
    shutil.copytree(tiny_data, copy, ignore=shutil.ignore_patterns(".cache"))
    splits = DatasetDir(copy).splits()
    every = sorted(set().union(*splits["cam"].values()))
    subset = sorted(splits["caption"]["train"])[::-1]  # any order asked: rows come in the shards' order
    assert set(subset) < set(every)
    alone = load_arrays(copy, subset, progress=False, cache=False)
    load_arrays(copy, every, progress=False)
    monkeypatch.setattr(model_inputs, "_decode", lambda *args: pytest.fail("decoded: the covering cache was not read"))
    served = load_arrays(copy, subset, progress=False)
    assert len(list((copy / ".cache").glob("arrays-*.npz"))) == 1  # served, not written again
    for name in ("index", "rgbd", "placement", "target", "boxes", "box_mask", "segmentation", "obstacle_ids",
                 "collision"):
        ours, theirs = getattr(served, name), getattr(alone, name)
        assert ours.dtype == theirs.dtype and ours.flags.c_contiguous and np.array_equal(ours, theirs), name
    assert served.captions == alone.captions and served.outcomes == alone.outcomes and served.names == alone.names
    for stale in (copy / ".cache").glob("arrays-*"):  # a cache whose name is not its episodes' key is not current
        stale.rename(stale.with_name(f"arrays-{IMAGE_SIZE}-0123456789abcdef{stale.suffix}"))

    class Decoded(Exception):
        pass

    def decode(*args):
        raise Decoded

    monkeypatch.setattr(model_inputs, "_decode", decode)
    with pytest.raises(Decoded):
        load_arrays(copy, subset, progress=False)
