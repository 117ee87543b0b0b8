"""`bila-sim export --format lerobot`: a LeRobotDataset v3.0 folder, read back with pyarrow and PyAV alone and
checked against LeRobot's invariants (timestamps on the fps grid, contiguous indices, episode ranges that agree
with the data rows and the videos' frames, statistics of the shapes LeRobot expects) and against the stored
episodes; the same bytes from one worker or two; bad input is one line and exit status 2. The slow test loads
the export with LeRobot 0.4.4 itself, in a virtual environment of its own."""

import importlib
import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import av
import numpy as np
import pytest

from bila_sim.cli import main
from bila_sim.data import DatasetDir, ReplayReport, export_lerobot
from bila_sim.data.replay import rebuild, stored_plan
from bila_sim.episode.run import approach_path
from bila_sim.errors import DatasetError
from bila_sim.language import display_name
from bila_sim.world.physics import TIMESTEP

pa = pytest.importorskip("pyarrow", reason="the LeRobot export needs bila[lerobot] (pyarrow)")
pq = pytest.importorskip("pyarrow.parquet")

module = importlib.import_module("bila_sim.data.export_lerobot")  # the package's name is the function
FPS = module.FPS
VIDEOS = (module.HEAD, module.TARGET)
STATS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")


def _cli(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def exported(tiny_data, tmp_path_factory) -> Path:
    """The first episode of each part of ``cam``, both cameras, made by two workers."""
    out = tmp_path_factory.mktemp("lerobot") / "tiny-lerobot"
    export_lerobot(tiny_data, out, "cam", workers=2, limit=1, target_camera=True, progress=False)
    return out


def _info(out: Path) -> dict:
    return json.loads((out / "meta" / "info.json").read_text(encoding="utf-8"))


def _episodes(out: Path) -> list[dict]:
    return pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()


def _frames(out: Path) -> dict[str, np.ndarray]:
    """The data file's columns (vectors as (rows, d) arrays)."""
    table = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    columns = {name: table[name].to_numpy(zero_copy_only=False) for name in table.column_names}
    return {name: np.stack(v) if v.dtype == object else v for name, v in columns.items()}


def _decode(path: Path) -> tuple[list[float], list[np.ndarray]]:
    """Every frame of a video and its timestamp (s), with PyAV."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = list(container.decode(stream))
        return [float(f.pts * stream.time_base) for f in frames], [f.to_ndarray(format="rgb24") for f in frames]


def test_a_frame_is_a_whole_number_of_physics_steps():
    assert module.STEPS_PER_FRAME * TIMESTEP * FPS == pytest.approx(1.0, abs=1e-12)
    assert module.frame_steps(41) == [0, 20, 40] and module.frame_steps(40) == [0, 20]


def test_info_and_layout(tiny_data, exported):
    cam = DatasetDir(tiny_data).splits()["cam"]
    info = _info(exported)
    episodes = _episodes(exported)
    assert {k: info[k] for k in ("codebase_version", "robot_type", "fps", "chunks_size", "data_files_size_in_mb",
                                 "video_files_size_in_mb", "total_episodes", "total_tasks")} == {
        "codebase_version": "v3.0", "robot_type": "bila_floating_hand", "fps": FPS, "chunks_size": 1000,
        "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "total_episodes": 3,
        "total_tasks": len({e["tasks"][0] for e in episodes})}
    assert info["splits"] == {"train": "0:1", "val": "1:2", "test": "2:3"}  # train, val, test, in that order
    assert [e["bila_index"] for e in episodes] == [cam["train"][0], cam["val"][0], cam["test"][0]]
    assert info["total_frames"] == sum(e["length"] for e in episodes)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    features = info["features"]
    assert list(features) == ["observation.state", "action", *VIDEOS, "timestamp", "frame_index", "episode_index",
                              "index", "task_index"]
    for name in ("observation.state", "action"):
        assert features[name]["dtype"] == "float32" and features[name]["shape"] == [8]
        assert features[name]["names"] == ["x", "y", "z", "qw", "qx", "qy", "qz", "grasp_closed"]
    for key in VIDEOS:
        assert {k: features[key][k] for k in ("dtype", "shape", "names")} == {
            "dtype": "video", "shape": [224, 224, 3], "names": ["height", "width", "channels"]}
        assert features[key]["info"] == {"video.height": 224, "video.width": 224, "video.codec": "h264",
                                         "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": FPS,
                                         "video.channels": 3, "has_audio": False}
    assert features["timestamp"] == {"dtype": "float32", "shape": [1], "names": None}
    files = sorted(p.relative_to(exported).as_posix() for p in exported.rglob("*") if p.is_file())
    assert files == ["bila_manifest.json", "data/chunk-000/file-000.parquet", "meta/bila.json",
                     "meta/episodes/chunk-000/file-000.parquet", "meta/info.json", "meta/stats.json",
                     "meta/tasks.parquet", *[f"videos/{key}/chunk-000/file-000.mp4" for key in VIDEOS]]


def test_frames_indices_and_episode_ranges(tiny_data, exported):
    data, frames, episodes = DatasetDir(tiny_data), _frames(exported), _episodes(exported)
    total = len(frames["index"])
    assert np.array_equal(frames["index"], np.arange(total))  # contiguous from 0 across episodes
    assert frames["timestamp"].dtype == np.float32
    assert np.abs(frames["timestamp"] - frames["frame_index"] / FPS).max() < 1e-4
    tasks = pq.read_table(exported / "meta" / "tasks.parquet")
    assert tasks.schema.pandas_metadata["index_columns"] == ["__index_level_0__"]  # pandas' index: the task
    task = dict(zip(tasks["task_index"].to_pylist(), tasks["__index_level_0__"].to_pylist(), strict=True))
    for k, e in enumerate(episodes):
        rows = slice(e["dataset_from_index"], e["dataset_to_index"])
        assert e["episode_index"] == k and e["data/chunk_index"] == 0 and e["data/file_index"] == 0
        assert e["dataset_from_index"] == (episodes[k - 1]["dataset_to_index"] if k else 0)  # back to back
        assert e["length"] == e["dataset_to_index"] - e["dataset_from_index"]
        assert set(frames["episode_index"][rows]) == {k} and np.array_equal(frames["frame_index"][rows],
                                                                            np.arange(e["length"]))
        assert {task[t] for t in frames["task_index"][rows].tolist()} == set(e["tasks"])
        record = data.record(e["bila_index"])
        assert e["length"] == len(module.frame_steps(record.steps))
        assert e["tasks"] == [f"place the {display_name(record.target, 'en')} on the "
                              f"{display_name(record.destination, 'en')}"]
    assert sum(e["length"] for e in episodes) == total == episodes[-1]["dataset_to_index"]


def test_videos_hold_each_episode_at_its_timestamps(exported):
    episodes = _episodes(exported)
    for key in VIDEOS:
        times, images = _decode(exported / "videos" / key / "chunk-000" / "file-000.mp4")
        assert len(images) == sum(e["length"] for e in episodes)  # one frame per data row
        assert np.abs(np.array(times) - np.arange(len(times)) / FPS).max() < 1e-4
        for e in episodes:
            first, last = e[f"videos/{key}/from_timestamp"], e[f"videos/{key}/to_timestamp"]
            assert (e[f"videos/{key}/chunk_index"], e[f"videos/{key}/file_index"]) == (0, 0)
            assert round(first * FPS) == e["dataset_from_index"] and round(last * FPS) == e["dataset_to_index"]
            assert last - first == pytest.approx(e["length"] / FPS, abs=1e-9)


def test_the_first_frame_is_the_stored_scene_with_the_hand_brought_in(tiny_data, exported):
    """The re-simulation starts from the stored settled scene, but with the hand (holding the target) brought
    to the pre-placement pose, a travel that is not simulated, while the stored before-image shows it parked:
    those pixels (5 to 8 % of the image) differ, the rest only by the codec's loss."""
    data = DatasetDir(tiny_data)
    _, images = _decode(exported / "videos" / module.HEAD / "chunk-000" / "file-000.mp4")
    for e in _episodes(exported):
        frame = images[round(e[f"videos/{module.HEAD}/from_timestamp"] * FPS)].astype(int)
        diff = np.abs(frame - data.record(e["bila_index"]).rgb.astype(int))
        assert np.median(diff) <= 3 and (diff.max(-1) > 40).mean() < 0.15, (np.median(diff), diff.mean())


def test_state_and_action_are_the_hand_and_its_commands(tiny_data, exported):
    data, frames = DatasetDir(tiny_data), _frames(exported)
    state, action = frames["observation.state"], frames["action"]
    assert state.dtype == action.dtype == np.float32
    for e in _episodes(exported):
        rows = slice(e["dataset_from_index"], e["dataset_to_index"])
        s, a = state[rows], action[rows]
        scene, record, config, _ = rebuild(data, e["bila_index"])
        plan = stored_plan(record)
        start, _ = approach_path(scene, plan, config.motion)
        hand, quat = scene.grasp.hand_for_target(start, plan.yaw)
        scene.close()
        quat = np.sign(quat[0]) * quat / np.linalg.norm(quat)  # stored with qw >= 0: one value per rotation
        assert np.allclose(s[0, :3], hand, atol=1e-6) and np.allclose(s[0, 3:7], quat, atol=1e-6)
        assert (s[:, 3] >= 0).all() and (a[:, 3] >= 0).all()
        steps = np.array(module.frame_steps(record.steps))
        assert np.array_equal(s[:, 7], (steps < record.release_step).astype(np.float32))  # 1 closed, 0 open
        assert np.array_equal(a[:-1], s[1:]) and np.array_equal(a[-1], s[-1])  # kinematic: the next pose


def test_stats_have_the_shapes_lerobot_expects(exported):
    stats = json.loads((exported / "meta" / "stats.json").read_text(encoding="utf-8"))
    features, frames = _info(exported)["features"], _frames(exported)
    total = len(frames["index"])
    assert list(stats) == list(features)
    for key, s in stats.items():
        assert list(s) == list(STATS), key
        shape = (3, 1, 1) if key in VIDEOS else tuple(features[key]["shape"])
        for name in STATS:
            assert np.array(s[name]).shape == ((1,) if name == "count" else shape), (key, name)
        assert s["count"] == [total]  # every frame (LeRobot samples at most 100 images of an episode of more)
        order = [np.array(s[n]) for n in ("min", "q01", "q10", "q50", "q90", "q99", "max")]
        assert all((lo <= hi + 1e-12).all() for lo, hi in zip(order, order[1:], strict=False)), key
        if key in VIDEOS:
            assert 0 <= np.min(s["min"]) and np.max(s["max"]) <= 1  # normalised to [0, 1]
    state = frames["observation.state"].astype(np.float64)  # pooled over the episodes: the whole
    for name, value in (("mean", state.mean(0)), ("std", state.std(0)), ("min", state.min(0)), ("max", state.max(0))):
        assert np.allclose(stats["observation.state"][name], value, rtol=0, atol=1e-9), name
    columns = pq.read_schema(exported / "meta" / "episodes" / "chunk-000" / "file-000.parquet").names
    assert {f"stats/{key}/{name}" for key in features for name in STATS} <= set(columns)


def test_aggregated_stats_are_those_of_all_frames():
    values = np.random.default_rng(0).normal(size=(50, 3))
    parts = [module.feature_stats(values[:10]), module.feature_stats(values[10:35]), module.feature_stats(values[35:])]
    whole = module.aggregate_stats([{"x": p} for p in parts])["x"]
    for name in ("mean", "std", "min", "max"):
        assert np.allclose(whole[name], module.feature_stats(values)[name], atol=1e-12), name
    assert whole["count"].tolist() == [50]


def test_image_stats_are_those_of_the_pixels():
    frames = np.random.default_rng(1).integers(0, 256, (4, 9, 7, 3), dtype=np.uint8)
    fast, pixels = module.image_stats(frames), module.feature_stats(frames.reshape(-1, 3))
    assert fast["count"].tolist() == [4]
    for name in STATS[:4] + STATS[5:]:
        assert fast[name].shape == (3, 1, 1) and np.allclose(fast[name].ravel(), pixels[name] / 255, atol=1e-12)


def test_files_fill_up_and_chunks_roll_over_as_lerobot_does():
    assert module.assign_files([60, 30, 10, 5], 100) == [(0, 0), (0, 0), (0, 1), (0, 1)]  # 100 would reach it
    assert module.assign_files([500], 100) == [(0, 0)]  # an episode larger than the limit gets a file alone
    assert module.assign_files([100] * 1001, 100)[-2:] == [(0, 999), (1, 0)]  # 1000 files per chunk


def test_episode_metadata_is_the_records(tiny_data, exported):
    data = DatasetDir(tiny_data)
    for e in _episodes(exported):
        record = data.record(e["bila_index"])
        assert (e["room"], e["destination"], e["target"], e["collision"]) == \
            (record.room, record.destination, record.target, record.collision)
        assert e["captions_en"] == record.texts("en") and e["captions_ja"] == record.texts("ja")
        assert [(o["kind"], o["subject"], o["object"], o["step"]) for o in e["outcomes"]] == \
            [(o.kind, o.subject, o.object, o.step) for o in record.outcomes]
        assert [(i["id"], i["name"], i["role"]) for i in e["instances"]] == \
            [(i.id, i.name, i.role) for i in record.instances]
        futures = record.futures
        if futures is None:
            assert np.isnan(e["p_collision"]) and e["probabilities"] == [] and e["hedged_captions_en"] == []
            continue
        assert e["p_collision"] == np.float32(futures.p("collision"))
        assert {(p["kind"], p["subject"], p["object"]): p["p"] for p in e["probabilities"]} == \
            {key: float(np.float32(p)) for key, p in futures.probabilities.items()}
        assert e["hedged_captions_en"] == [c.text for c in futures.captions if c.lang == "en"]
    assert json.loads((exported / "meta" / "bila.json").read_text())["split"] == "cam"


def test_the_same_bytes_from_one_worker_as_from_two(tiny_data, exported, tmp_path):
    out = tmp_path / "one"
    done = _cli("export", str(tiny_data), "--format", "lerobot", "--out", str(out), "--split", "cam", "--limit", "1",
                "--workers", "1", "--target-camera")
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[:2] == [f"wrote {out} (lerobot): 1 configuration", "  cam: train 1, val 1, test 1"]
    mine = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert mine == sorted(p.relative_to(exported) for p in exported.rglob("*") if p.is_file())
    for name in mine:
        assert (out / name).read_bytes() == (exported / name).read_bytes(), name


def test_a_replay_that_differs_is_refused_and_leaves_nothing(tiny_data, tmp_path, monkeypatch):
    def differs(data_dir, index, observer=None, rollout=None):
        return ReplayReport(index, True, True, [(5, 6, 1, 2, 0.5)], [], [], [])

    monkeypatch.setattr(module, "replay", differs)
    with pytest.raises(DatasetError, match="does not reproduce the stored episode"):
        export_lerobot(tiny_data, tmp_path / "out", limit=1, workers=1, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_bad_input_is_one_line_and_exit_2(tiny_data, exported, tmp_path, capsys):
    empty = tmp_path / "empty"  # a dataset whose splits hold no episode
    empty.mkdir()
    for name in ["manifest.json", *(p.name for p in tiny_data.glob("shard-*.h5"))]:
        (empty / name).symlink_to(tiny_data / name)
    (empty / "splits.json").write_text(json.dumps({"cam": {"train": [], "val": [], "test": []}}))
    outs = tmp_path / "outs"
    outs.mkdir()
    data = str(tiny_data)
    cases = [
        ((data, "--out", str(exported)), "already exists"),
        ((data, "--out", str(outs / "a"), "--split", "nope"), "unknown split 'nope'"),
        ((data, "--out", str(outs / "b"), "--split", "cam", "--split", "caption"), "writes one split"),
        ((str(empty), "--out", str(outs / "c")), "has no episodes"),
        ((data, "--out", str(outs / "d"), "--limit", "0"), "--limit 0"),
        ((data, "--out", str(outs / "e"), "--workers", "0"), "--workers 0"),
        ((data, "--out", str(outs / "no" / "f")), "does not exist"),
        ((str(tmp_path / "missing"), "--out", str(outs / "g")), "is not a folder"),
    ]
    for args, message in cases:
        assert main(["export", "--format", "lerobot", *args]) == 2  # the command line's own error path (quick)
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("bila-sim: error: ") and message in err, err
    assert main(["export", data, "--format", "hf", "--out", str(outs / "h"), "--limit", "2"]) == 2
    assert "--limit: only --format lerobot takes these" in capsys.readouterr().err
    done = _cli("export", data, "--format", "lerobot", "--out", str(exported))  # and as a user runs it
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "already exists" in done.stderr
    assert list(outs.iterdir()) == []  # nothing half-written anywhere


LOAD = """
import json, sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset
try:  # torchcodec needs FFmpeg's shared libraries on the system; LeRobot's other decoder is PyAV
    from torchcodec.decoders import VideoDecoder  # noqa: F401
    backend = "torchcodec"
except (ImportError, RuntimeError, OSError):
    backend = "pyav"
ds = LeRobotDataset(repo_id="bila/tiny", root=sys.argv[1], video_backend=backend)
first, last = ds[0], ds[len(ds) - 1]
read = sum(1 for i in range(len(ds)) if ds[i]["index"].item() == i)  # every frame, decoded at its timestamp
windows = LeRobotDataset(repo_id="bila/tiny", root=sys.argv[1], video_backend=backend,
                         delta_timestamps={"observation.images.head": [-0.04, 0.0], "action": [0.0, 0.04]})
window = windows[int(ds.meta.episodes[1]["dataset_from_index"])]  # an episode's first frame: padded before
print(json.dumps({"backend": backend, "episodes": ds.num_episodes, "frames": ds.num_frames, "fps": ds.fps,
                  "read": read, "keys": sorted(first), "task": first["task"],
                  "shapes": {k: list(v.shape) for k, v in first.items() if hasattr(v, "shape")},
                  "first_head": first["observation.images.head"].mean((1, 2)).tolist(),
                  "last_episode": int(last["episode_index"]), "splits": ds.meta.info["splits"],
                  "episode_columns": ds.meta.episodes.column_names,
                  "window": list(window["observation.images.head"].shape),
                  "window_pad": window["observation.images.head_is_pad"].tolist(),
                  "image_mean": ds.meta.stats["observation.images.head"]["mean"].tolist()}))
"""


@pytest.mark.slow
def test_lerobot_loads_the_export(exported, tmp_path):
    """LeRobot 0.4.4, the release for Python 3.11, in a virtual environment of its own (its torch is older than
    bila's), loads the folder offline and reads frames from it; skipped, with pip's last line, if it cannot be
    installed here."""
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = str(env_dir / "bin" / "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    pip = subprocess.run([python, "-m", "pip", "install", "--quiet", "lerobot==0.4.4"], capture_output=True,
                         text=True, timeout=3600, env=env)
    if pip.returncode != 0:
        pytest.skip(f"pip install lerobot==0.4.4 failed: {(pip.stderr or pip.stdout).strip().splitlines()[-1]}")
    env.update(HF_HUB_OFFLINE="1", HF_LEROBOT_HOME=str(tmp_path / "home"))
    done = subprocess.run([python, "-c", LOAD, str(exported)], capture_output=True, text=True, timeout=600,
                          env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    info = _info(exported)
    assert (loaded["episodes"], loaded["frames"], loaded["fps"]) == (3, info["total_frames"], FPS)
    assert set(loaded["keys"]) == {"observation.state", "action", *VIDEOS, "timestamp", "frame_index",
                                   "episode_index", "index", "task_index", "task"}
    assert loaded["shapes"][module.HEAD] == [3, 224, 224] and loaded["shapes"]["observation.state"] == [8]
    assert loaded["task"] == _episodes(exported)[0]["tasks"][0] and loaded["last_episode"] == 2
    assert loaded["splits"] == info["splits"] and np.array(loaded["image_mean"]).shape == (3, 1, 1)
    assert loaded["read"] == info["total_frames"]
    _, images = _decode(exported / "videos" / module.HEAD / "chunk-000" / "file-000.mp4")
    assert np.allclose(loaded["first_head"], images[0].mean((0, 1)) / 255, atol=2e-3)  # the frame PyAV decodes
    assert {"bila_index", "collision", "outcomes", "captions_en", "p_collision"} <= set(loaded["episode_columns"])
    assert loaded["window"] == [2, 3, 224, 224] and loaded["window_pad"] == [True, False]
