"""``bila-sim export DIR --format lerobot --out OUT``: a LeRobotDataset v3.0 folder of the placements, re-simulated.

The contract is LeRobot 0.4.4's (the last release for Python 3.11; huggingface/lerobot at tag v0.4.4), written
with pyarrow and PyAV alone (the ``lerobot`` package is never imported):
``src/lerobot/datasets/utils.py`` (the path templates, ``DEFAULT_FEATURES``, ``create_empty_dataset_info``,
``update_chunk_file_indices``, ``load_tasks``: a pandas frame indexed by the task), ``lerobot_dataset.py``
(``LeRobotDatasetMetadata.load_metadata``; ``_save_episode_data`` and ``_save_episode_video``: the columns of
``meta/episodes``; ``__getitem__``: episode rows are looked up by position), ``compute_stats.py`` (min, max,
mean, std, count and the quantiles q01, q10, q50, q90, q99; images per channel, shape (3, 1, 1), in [0, 1];
``aggregate_stats``) and ``video_utils.py`` (``get_video_info``: a video feature's ``info``;
``concatenate_video_files``: episodes joined by remuxing, not re-encoding).

An exported episode is the placement as a robot dataset sees it, made by replaying the stored plan
(`bila_sim.data.replay.replay`, refused unless it reproduces the stored events and outcomes):

- frames every `STEPS_PER_FRAME` physics steps from the first (`FPS` frames per second of simulated time), each
  the head camera's RGB (``observation.images.head``) and, with ``target_camera``, the hand's close-up camera
  (``observation.images.target``, bila's ``target_rgb`` view; it about doubles the rendering time);
- ``observation.state``: the hand body's pose (position, quaternion w x y z) and whether the grasp is closed (1)
  or open (0); ``action``: the pose the hand is commanded to at the next frame (the mocap target; the last
  frame holds its own) and whether the grasp is then closed: the hand is kinematic, so the next state's pose is
  the action's;
- one task per episode, "place the {target} on the {destination}" in English display names, and as extra
  columns of ``meta/episodes`` what bila knows of it: its bila index, room, instances, collision label,
  outcomes, the futures' p(collision) and probabilities, the captions and the hedged captions.

Episodes are those of ONE split of splits.json (bila's splits overlap), its train, val and test parts in that
order: info.json's ``splits`` names their ranges of episode indices.

Each episode is re-simulated and its clips encoded (`bila_sim.viz.video.write_video`, H.264) by a worker of the
generator's pool (`bila_sim.data.pool`); this process then joins the clips and writes the tables, so the folder's
bytes are the same whatever the number of workers.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_sim.data.export_common import ExportReport, check_out, outcome_rows, probability_rows
from bila_sim.data.pool import run_local, tick
from bila_sim.data.replay import replay
from bila_sim.data.schema import MANIFEST
from bila_sim.data.shards import DatasetDir, DatasetError
from bila_sim.data.splits import PARTS
from bila_sim.episode.futures import Futures
from bila_sim.errors import ConfigError, MissingDependencyError
from bila_sim.files import replacing
from bila_sim.language import display_name
from bila_sim.viz.video import muxer_options, require_av, step_grid, write_video
from bila_sim.world.physics import TIMESTEP
from bila_sim.world.scene import HEAD_CAMERA, TARGET_CAMERA, Scene

CODEBASE_VERSION = "v3.0"
FPS = 25
"""Frames per second of simulated time. 30 is no whole number of 2 ms physics steps (16.7); at 25 a frame is
exactly `STEPS_PER_FRAME` steps, so each timestamp (frame_index / fps, as LeRobot requires within 0.1 ms) is
the simulated time of its frame since the first."""
STEPS_PER_FRAME = round(1 / (FPS * TIMESTEP))
ROBOT_TYPE = "bila_floating_hand"
CHUNK_SIZE = 1000
"""Files per chunk folder (LeRobot's ``DEFAULT_CHUNK_SIZE``)."""
DATA_FILE_SIZE_IN_MB = 100
VIDEO_FILE_SIZE_IN_MB = 200
"""A data (video) file takes episodes until the next would bring it to this size (LeRobot's defaults)."""

CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
INFO_PATH, STATS_PATH, TASKS_PATH = "meta/info.json", "meta/stats.json", "meta/tasks.parquet"
BILA_PATH = "meta/bila.json"
"""Which bila split and episodes the folder holds (LeRobot reads no such file)."""

HEAD, TARGET = "observation.images.head", "observation.images.target"
CAMERAS = {HEAD: HEAD_CAMERA, TARGET: TARGET_CAMERA}
"""Video features and the bila camera each is rendered from."""
POSE = ("x", "y", "z", "qw", "qx", "qy", "qz")
STATE_NAMES = ACTION_NAMES = (*POSE, "grasp_closed")
"""Of ``observation.state`` (the hand's pose, whether the grasp is closed) and of ``action`` (the pose commanded
next, whether the grasp is to be closed then)."""
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
INDEX_FEATURES = {name: {"dtype": dtype, "shape": [1], "names": None} for name, dtype in (
    ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"), ("index", "int64"),
    ("task_index", "int64"))}
"""LeRobot's ``DEFAULT_FEATURES``: every dataset has them, after its own."""
META_FIELDS = ("steps", "room", "destination", "target", "collision", "instances", "outcomes", "captions")
"""The stored fields an episode's metadata is made of (no image is read)."""


def _pyarrow():
    """pyarrow and its parquet module, or a `MissingDependencyError` saying how to install them."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MissingDependencyError("the LeRobot export needs pyarrow: pip install 'bila[lerobot]' "
                                     "(or pip install pyarrow)") from None
    return pa, pq


def frame_steps(steps: int) -> list[int]:
    """The physics steps (of ``steps``) that are frames: every `STEPS_PER_FRAME` from the first, without a clip's
    last step off this grid (its timestamp would not be frame_index / fps)."""
    return step_grid(steps, STEPS_PER_FRAME, last=False)


def task_text(target: str, destination: str) -> str:
    """The LeRobot task of an episode: the placement in words (English display names of catalogue entries)."""
    return f"place the {display_name(target, 'en')} on the {display_name(destination, 'en')}"


# ---- one episode, in a worker ----------------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeJob:
    """What a worker needs to re-simulate and render one episode."""

    data_dir: str
    index: int
    """The bila episode."""
    position: int
    """Its LeRobot ``episode_index``."""
    steps: int
    videos: tuple[str, ...]
    """The video features to render."""
    folder: str
    """Where its clips go (one mp4 per video feature, joined into the dataset's files afterwards)."""


@dataclass
class RenderedEpisode:
    """One episode's frames: state and action per frame, a clip per video feature and the clips' statistics."""

    position: int
    state: np.ndarray
    action: np.ndarray
    clips: dict[str, str]
    image_stats: dict[str, dict[str, np.ndarray]]

    @property
    def length(self) -> int:
        return len(self.state)


def _one_sign(poses: np.ndarray) -> np.ndarray:
    """Poses (x, y, z, qw, qx, qy, qz) with every quaternion on the half qw >= 0: q and -q are one rotation,
    but a learner (and the stats) would see two values of it, as MuJoCo gives either."""
    return np.where(poses[:, 3:4] < 0, poses * np.array([1, 1, 1, -1, -1, -1, -1]), poses)


def render_episode(job: EpisodeJob) -> RenderedEpisode:
    """Replay ``job``'s episode, recording the hand and rendering the cameras at every frame; a `DatasetError`
    if the replay does not reproduce the stored episode (the export would show what was not recorded)."""
    wanted = set(frame_steps(job.steps))
    hand, command, grasp, frames = [], [], [], {key: [] for key in job.videos}

    def grab(scene: Scene, step: int) -> None:
        if step not in wanted:
            return
        d = scene.data
        body = d.body("hand")
        hand.append(np.concatenate([body.xpos, body.xquat]))
        command.append(np.concatenate([d.mocap_pos[0], d.mocap_quat[0]]))
        grasp.append(float(d.eq_active[scene.model.equality("grasp").id]))
        for key in job.videos:
            frames[key].append(scene.renderer.rgbd(d, CAMERAS[key])[0])

    report = replay(job.data_dir, job.index, grab)
    if not report.agrees or len(hand) != len(wanted):
        raise DatasetError(f"episode {job.index} of {job.data_dir}: its replay does not reproduce the stored "
                           f"episode, so its frames would not show what was recorded; `bila-sim replay "
                           f"{job.data_dir} --episode {job.index}` says how it differs")
    state = np.column_stack([_one_sign(np.array(hand)), grasp]).astype(np.float32)
    # The action at a frame is what the hand is driven to by the next one; the last frame holds still.
    action = np.column_stack([_one_sign(np.array(command[1:] + command[-1:])), grasp[1:] + grasp[-1:]])
    action = action.astype(np.float32)
    clips = {}
    for key in job.videos:
        clips[key] = str(Path(job.folder) / f"{job.position:06d}-{key}.mp4")
        write_video(frames[key], clips[key], FPS)
    stats = {key: image_stats(np.stack(frames[key])) for key in job.videos}
    tick(1)
    return RenderedEpisode(job.position, state, action, clips, stats)


def _render_all(jobs: list[EpisodeJob], workers: int, progress: bool) -> list[RenderedEpisode]:
    """Every job's episode, in position order: in this process for one worker (no process to start, and a GL
    context of its own), else in the generator's pool of ``workers``."""
    if workers <= 1 or len(jobs) <= 1:
        bar = tqdm(total=len(jobs), unit="episode", desc="re-simulating", disable=not progress)
        done = []
        for job in jobs:
            done.append(render_episode(job))
            bar.update(1)
        bar.close()
    else:
        done = list(run_local(render_episode, jobs, workers, len(jobs), progress, "episode"))
    return sorted(done, key=lambda e: e.position)


# ---- statistics (LeRobot's compute_stats) ----------------------------------------------------------------


def feature_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of a (frames, d) array over its frames, each of shape (d,), and ``count`` (1,). The quantiles
    are exact (LeRobot estimates them from histograms)."""
    v = np.asarray(values, np.float64)
    out = {"min": v.min(0), "max": v.max(0), "mean": v.mean(0), "std": v.std(0), "count": np.array([len(v)])}
    out.update({key: np.quantile(v, q, axis=0) for key, q in QUANTILES.items()})
    return out


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel statistics of (n, H, W, 3) uint8 frames, in [0, 1] with shape (3, 1, 1); ``count`` is n (as
    LeRobot counts the images it sampled: every one, for fewer than 100). From each channel's histogram: the same
    numbers as `feature_stats` of its pixels, a hundred times faster."""
    channels = [_histogram_stats(np.bincount(frames[..., c].ravel(), minlength=256)) for c in range(3)]
    out = {key: np.array([c[key] for c in channels]).reshape(3, 1, 1) / 255.0 for key in channels[0]}
    return {**out, "count": np.array([len(frames)])}


def _histogram_stats(counts: np.ndarray) -> dict[str, float]:
    """min, max, mean, std and the quantiles of the values 0..255 counted by ``counts``; the quantiles
    interpolated between order statistics as `numpy.quantile` does."""
    values, n = np.arange(len(counts), dtype=np.float64), int(counts.sum())
    mean = float(values @ counts) / n
    present, cumulative = np.flatnonzero(counts), np.cumsum(counts)

    def ranked(i: int) -> float:  # the i-th smallest value, from 0
        return float(np.searchsorted(cumulative, i, side="right"))

    out = {"min": float(present[0]), "max": float(present[-1]), "mean": mean,
           "std": float(np.sqrt(((values - mean) ** 2) @ counts / n))}
    for key, q in QUANTILES.items():
        at = q * (n - 1)
        low = int(np.floor(at))
        out[key] = ranked(low) + (at - low) * (ranked(min(low + 1, n - 1)) - ranked(low))
    return out


def aggregate_stats(episodes: Sequence[dict[str, dict[str, np.ndarray]]]) -> dict[str, dict[str, np.ndarray]]:
    """The dataset's statistics from its episodes' (LeRobot's ``aggregate_stats``): min of mins, max of maxes,
    count-weighted means and quantiles, and the pooled variance (each episode's own plus its mean's offset)."""
    out = {}
    for key in episodes[0]:
        stats = [e[key] for e in episodes]
        counts = np.array([s["count"][0] for s in stats], np.float64)
        mean = _weighted([s["mean"] for s in stats], counts)
        variance = _weighted([s["std"] ** 2 + (s["mean"] - mean) ** 2 for s in stats], counts)
        out[key] = {"min": np.min([s["min"] for s in stats], 0), "max": np.max([s["max"] for s in stats], 0),
                    "mean": mean, "std": np.sqrt(variance), "count": np.array([int(counts.sum())]),
                    **{q: _weighted([s[q] for s in stats], counts) for q in QUANTILES}}
    return out


def _weighted(values: Sequence[np.ndarray], counts: np.ndarray) -> np.ndarray:
    """The ``counts``-weighted mean of same-shaped arrays, one per episode."""
    stacked = np.stack(values)
    w = counts.reshape(len(counts), *[1] * (stacked.ndim - 1))
    return (stacked * w).sum(0) / counts.sum()


# ---- files -----------------------------------------------------------------------------------------------


def assign_files(sizes_mb: Sequence[float], limit_mb: float) -> list[tuple[int, int]]:
    """(chunk_index, file_index) of each episode, in order: a file takes episodes until the next would bring it
    to ``limit_mb`` (it always takes one), and file numbers run through chunks of `CHUNK_SIZE` files as LeRobot's
    ``update_chunk_file_indices`` steps them."""
    out, n, used = [], 0, 0.0
    for size in sizes_mb:
        if used and used + size >= limit_mb:
            n, used = n + 1, 0.0
        used += size
        out.append(divmod(n, CHUNK_SIZE))
    return out


def concatenate_clips(clips: Sequence[str], out: Path) -> None:
    """Join clips of one encoder's settings into ``out`` by remuxing their packets (no re-encoding), each clip's
    timestamps shifted to follow the last: frame k of the file is at k / fps, and each clip begins with a
    keyframe (as LeRobot's ``concatenate_video_files`` joins episodes)."""
    av = require_av()
    with av.open(clips[0]) as first, av.open(str(out), "w", format="mp4", options=muxer_options(".mp4")) as output:
        template = first.streams.video[0]
        extradata, time_base = template.codec_context.extradata, template.time_base
        stream = output.add_stream_from_template(template)
        stream.time_base = time_base
        offset = 0
        for clip in clips:
            with av.open(clip) as source:
                video = source.streams.video[0]
                if video.codec_context.extradata != extradata or video.time_base != time_base:
                    raise DatasetError(f"{clip} was encoded otherwise than {clips[0]}: they cannot be joined")
                for packet in source.demux(video):
                    if packet.dts is None:  # the demuxer's empty packet at the end
                        continue
                    packet.pts += offset
                    packet.dts += offset
                    packet.stream = stream
                    output.mux(packet)
                offset += video.duration


def video_info(path: Path) -> dict[str, object]:
    """A video feature's ``info``, read from its first file as LeRobot's ``get_video_info`` reads it."""
    av = require_av()
    with av.open(str(path)) as container:
        s = container.streams.video[0]
        return {"video.height": s.height, "video.width": s.width, "video.codec": s.codec.canonical_name,
                "video.pix_fmt": s.pix_fmt, "video.is_depth_map": False, "video.fps": int(s.base_rate),
                "video.channels": 3, "has_audio": bool(container.streams.audio)}


def _vectors(pa, array: np.ndarray):
    """A (rows, d) float32 array as a fixed-size list column (what ``datasets.Sequence(length=d)`` stores)."""
    return pa.FixedSizeListArray.from_arrays(pa.array(array.reshape(-1), pa.float32()), array.shape[1])


def _frame_columns(episode: RenderedEpisode, first_index: int, task_index: int) -> dict[str, np.ndarray]:
    """The per-frame columns of ``episode``, whose first frame is frame ``first_index`` of the dataset."""
    frame = np.arange(episode.length)
    return {"observation.state": episode.state, "action": episode.action,
            "timestamp": (frame / FPS).astype(np.float32), "frame_index": frame,
            "episode_index": np.full(episode.length, episode.position), "index": first_index + frame,
            "task_index": np.full(episode.length, task_index)}


def _data_table(pa, columns: dict[str, np.ndarray]):
    """The data parquet's table: columns in the features' order, typed as LeRobot's ``hf_features`` are
    (vectors as fixed-size lists of float32, ``timestamp`` float32, the indices int64)."""
    def column(v: np.ndarray):
        if v.ndim == 2:
            return _vectors(pa, v)
        return pa.array(v, pa.float32() if v.dtype == np.float32 else pa.int64())

    return pa.table({name: column(v) for name, v in columns.items()})


def _episode_stats(episode: RenderedEpisode, columns: dict, videos: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
    """An episode's statistics per feature, in the features' order (LeRobot's ``compute_episode_stats``)."""
    stats = {name: feature_stats(columns[name]) for name in ("observation.state", "action")}
    stats.update({key: episode.image_stats[key] for key in videos})
    stats.update({name: feature_stats(columns[name][:, None]) for name in INDEX_FEATURES})
    return stats


def _tasks_table(pa, tasks: Sequence[str]):
    """meta/tasks.parquet: what ``pandas.DataFrame({"task_index": ...}, index=tasks).to_parquet`` writes (LeRobot
    reads it with pandas and looks tasks up by the index), without pandas."""
    pandas = {"index_columns": ["__index_level_0__"], "column_indexes": [
        {"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
         "metadata": {"encoding": "UTF-8"}}], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
         "metadata": None},
        {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
         "metadata": None}], "attributes": {}}
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      "__index_level_0__": pa.array(list(tasks), pa.string())})
    return table.replace_schema_metadata({"pandas": json.dumps(pandas)})


def _bila_types(pa) -> dict:
    """The types of the bila columns of meta/episodes that inference could get wrong (empty lists)."""
    small = pa.int16()
    return {
        "instances": pa.list_(pa.struct([("id", pa.uint8()), ("name", pa.string()), ("role", pa.string())])),
        "outcomes": pa.list_(pa.struct([("kind", pa.string()), ("subject", small), ("object", small),
                                        ("step", pa.int32()), ("cause", small), ("evidence", small),
                                        ("impulse", pa.float32()), ("speed", pa.float32())])),
        "p_collision": pa.float32(),
        "probabilities": pa.list_(pa.struct([("kind", pa.string()), ("subject", small), ("object", small),
                                             ("p", pa.float32())])),
        **{f"{kind}_{lang}": pa.list_(pa.string()) for kind in ("captions", "hedged_captions")
           for lang in ("en", "ja")},
    }


def _bila_row(index: int, fields: dict, futures: Futures | None) -> dict[str, object]:
    """What bila knows of an episode, for its row of meta/episodes."""
    hedged = futures.captions if futures else ()
    return {"bila_index": index, "room": fields["room"], "destination": fields["destination"],
            "target": fields["target"], "collision": fields["collision"],
            "instances": [{"id": i.id, "name": i.name, "role": i.role} for i in fields["instances"]],
            "outcomes": outcome_rows(fields["outcomes"]),
            "p_collision": futures.p("collision") if futures else float("nan"),
            "probabilities": probability_rows(futures),
            **{f"captions_{lang}": [c.text for c in fields["captions"] if c.lang == lang] for lang in ("en", "ja")},
            **{f"hedged_captions_{lang}": [c.text for c in hedged if c.lang == lang] for lang in ("en", "ja")}}


# ---- the export ------------------------------------------------------------------------------------------


def _parts(data: DatasetDir, split: str, limit: int | None) -> dict[str, list[int]]:
    """The bila episodes of each part of ``split`` (the first ``limit`` of each), in splits.json's order."""
    table = data.splits()
    if split not in table:
        raise ConfigError(f"unknown split {split!r}; {data.path} has the splits: {', '.join(sorted(table))}")
    parts = {part: [int(i) for i in table[split].get(part, [])][:limit] for part in PARTS}
    if not any(parts.values()):
        raise ConfigError(f"split {split!r} of {data.path} has no episodes: there is nothing to export")
    return parts


def _stored_fields(data: DatasetDir, order: Sequence[int]) -> dict[int, dict]:
    """`META_FIELDS` of each episode of ``order``; a `DatasetError` if splits.json lists one no shard holds."""
    fields = dict(data.read_episodes(order, META_FIELDS))
    missing = sorted(set(order) - set(fields))
    if missing:
        raise DatasetError(f"{data.path}: splits.json lists episodes {missing[:5]} that no shard holds; "
                           f"run `bila-sim validate {data.path}` and regenerate the missing shards")
    return fields


def _write_data(pa, pq, root: Path, tables: Sequence) -> list[tuple[int, int]]:
    """Write the episodes' frame tables into data files; each episode's (chunk, file)."""
    where = assign_files([t.nbytes / 2**20 for t in tables], DATA_FILE_SIZE_IN_MB)
    for place in dict.fromkeys(where):
        path = root / DATA_PATH.format(chunk_index=place[0], file_index=place[1])
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables([t for t, w in zip(tables, where, strict=True) if w == place]), path)
    return where


def _write_videos(root: Path, key: str, episodes: Sequence[RenderedEpisode]) -> dict[str, list]:
    """Join the episodes' clips of video feature ``key`` into its files; their meta/episodes columns."""
    clips = [e.clips[key] for e in episodes]
    where = assign_files([Path(c).stat().st_size / 2**20 for c in clips], VIDEO_FILE_SIZE_IN_MB)
    columns: dict[str, list] = {f"videos/{key}/{name}": [] for name in
                                ("chunk_index", "file_index", "from_timestamp", "to_timestamp")}
    for place in dict.fromkeys(where):
        path = root / VIDEO_PATH.format(video_key=key, chunk_index=place[0], file_index=place[1])
        path.parent.mkdir(parents=True, exist_ok=True)
        concatenate_clips([c for c, w in zip(clips, where, strict=True) if w == place], path)
    frames, last = 0, None
    for episode, place in zip(episodes, where, strict=True):
        frames = 0 if place != last else frames
        for name, value in zip(columns, (*place, frames / FPS, (frames + episode.length) / FPS), strict=True):
            columns[name].append(value)
        frames, last = frames + episode.length, place
    return columns


def _json(value: object) -> str:
    """JSON as LeRobot writes its metadata (indent 4, UTF-8 as is)."""
    return json.dumps(value, indent=4, ensure_ascii=False) + "\n"


def _lists(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, list]]:
    return {key: {name: v.tolist() for name, v in s.items()} for key, s in stats.items()}


def export_lerobot(root: str | Path, out: str | Path, split: str = "cam", workers: int | None = None,
                   limit: int | None = None, target_camera: bool = False, progress: bool = True) -> ExportReport:
    """Write split ``split`` of dataset ``root`` (the first ``limit`` episodes of each part) as a LeRobotDataset
    v3.0 folder ``out`` (which must not exist yet; written under a temporary name and renamed when complete),
    re-simulating each episode in ``workers`` processes (default: the cores). The bytes do not depend on
    ``workers``."""
    pa, pq = _pyarrow()
    data, out = DatasetDir(root), Path(out)
    check_out(out)
    if limit is not None and limit < 1:
        raise ConfigError(f"--limit {limit}: give the number of episodes of each part to export, at least 1")
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise ConfigError(f"--workers {workers}: give at least 1 process")
    parts = _parts(data, split, limit)
    order = [i for part in PARTS for i in parts[part]]
    fields = _stored_fields(data, order)
    videos = (HEAD, TARGET) if target_camera else (HEAD,)
    require_av()  # before the re-simulation, not after it
    episode_tasks = [task_text(fields[i]["target"], fields[i]["destination"]) for i in order]
    tasks = list(dict.fromkeys(episode_tasks))  # numbered in order of first appearance, as LeRobot does
    rows = [_bila_row(i, fields[i], data.futures(i)) for i in order]  # a stale futures file fails before the work
    with replacing(out) as tmp:
        (tmp / "clips").mkdir(parents=True)
        jobs = [EpisodeJob(str(data.path), i, k, fields[i]["steps"], videos, str(tmp / "clips"))
                for k, i in enumerate(order)]
        episodes = _render_all(jobs, workers, progress)
        lerobot, stats = _write_frames(pa, pq, tmp, episodes, [tasks.index(t) for t in episode_tasks], videos)
        table = {"episode_index": lerobot.pop("episode_index"), "tasks": [[t] for t in episode_tasks], **lerobot,
                 **{name: [r[name] for r in rows] for name in rows[0]}}
        types = _bila_types(pa)
        path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True)
        pq.write_table(pa.table({name: pa.array(v, types.get(name)) for name, v in table.items()}), path)
        pq.write_table(_tasks_table(pa, tasks), tmp / TASKS_PATH)
        shutil.rmtree(tmp / "clips")
        info = _info(tmp, parts, episodes, len(tasks), videos)
        (tmp / INFO_PATH).write_text(_json(info), encoding="utf-8")
        (tmp / STATS_PATH).write_text(_json(_lists(aggregate_stats(stats))), encoding="utf-8")
        (tmp / BILA_PATH).write_text(_json({"split": split, "limit": limit, "episodes": parts}), encoding="utf-8")
        shutil.copyfile(data.path / MANIFEST, tmp / "bila_manifest.json")
    return ExportReport(out, "lerobot", {split: {part: len(parts[part]) for part in PARTS}}, [
        f"{len(order)} episodes, {info['total_frames']} frames at {FPS} fps, {len(tasks)} tasks; videos: "
        + ", ".join(f"{key} ({info['features'][key]['info']['video.codec']})" for key in videos)])


def _write_frames(pa, pq, root: Path, episodes: Sequence[RenderedEpisode], task_index: Sequence[int],
                  videos: Sequence[str]) -> tuple[dict[str, list], list[dict]]:
    """Write the episodes' data and video files; LeRobot's columns of meta/episodes but ``tasks``, and each
    episode's statistics."""
    starts = np.cumsum([0] + [e.length for e in episodes]).tolist()
    columns = [_frame_columns(e, starts[k], task_index[k]) for k, e in enumerate(episodes)]
    stats = [_episode_stats(e, c, videos) for e, c in zip(episodes, columns, strict=True)]
    data_files = _write_data(pa, pq, root, [_data_table(pa, c) for c in columns])
    table: dict[str, list] = {
        "episode_index": [e.position for e in episodes], "length": [e.length for e in episodes],
        "data/chunk_index": [w[0] for w in data_files], "data/file_index": [w[1] for w in data_files],
        "dataset_from_index": starts[:-1], "dataset_to_index": starts[1:]}
    for key in videos:
        table.update(_write_videos(root, key, episodes))
    table.update({"meta/episodes/chunk_index": [0] * len(episodes), "meta/episodes/file_index": [0] * len(episodes)})
    for key, feature in stats[0].items():
        table.update({f"stats/{key}/{name}": [s[key][name].tolist() for s in stats] for name in feature})
    return table, stats


def _info(root: Path, parts: dict[str, list[int]], episodes: Sequence[RenderedEpisode], n_tasks: int,
          videos: Sequence[str]) -> dict[str, object]:
    """meta/info.json (LeRobot's ``create_empty_dataset_info``, filled in), the videos' info read from their files."""
    splits, start = {}, 0
    for part in PARTS:
        if parts[part]:
            splits[part] = f"{start}:{start + len(parts[part])}"
            start += len(parts[part])
    features: dict[str, dict] = {
        "observation.state": {"dtype": "float32", "shape": [len(STATE_NAMES)], "names": list(STATE_NAMES)},
        "action": {"dtype": "float32", "shape": [len(ACTION_NAMES)], "names": list(ACTION_NAMES)}}
    for key in videos:
        info = video_info(root / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0))
        features[key] = {"dtype": "video", "shape": [info["video.height"], info["video.width"], 3],
                         "names": ["height", "width", "channels"], "info": info}
    return {"codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE, "total_episodes": len(episodes),
            "total_frames": sum(e.length for e in episodes), "total_tasks": n_tasks, "chunks_size": CHUNK_SIZE,
            "data_files_size_in_mb": DATA_FILE_SIZE_IN_MB, "video_files_size_in_mb": VIDEO_FILE_SIZE_IN_MB,
            "fps": FPS, "splits": splits, "data_path": DATA_PATH, "video_path": VIDEO_PATH,
            "features": {**features, **INDEX_FEATURES}}
