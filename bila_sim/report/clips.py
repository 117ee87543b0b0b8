"""Clips: a stored episode's placement re-simulated into a video, with the simulated time under it.

Only the before-images of an episode are stored; a clip is made on demand by
replaying the stored plan (`episode_clip`, behind ``bila-sim show --video``;
`render_clips`, behind ``bila-sim browse``, in parallel and reused while
current) and encoding the head camera's frames with `bila_sim.viz.video.write_video`.
Frames are shown in slow motion (`SPEED`) with the simulated time and what has
happened so far in a bar under them. `recorded_clip` makes the episode's Rerun
recording (`bila_sim.report.rerun`) in the same replay, so that a site with
recordings simulates each episode once.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_sim.data.replay import ReplayReport, replay_frames
from bila_sim.data.shards import DatasetDir, EpisodeRecord
from bila_sim.errors import BilaError, ConfigError
from bila_sim.files import write_text
from bila_sim.report.rerun import FRAME_EVERY, RecordingInfo, check_recording_path, record_replay, require_rerun
from bila_sim.viz.preview import label
from bila_sim.viz.video import FPS, ClipInfo, require_av, step_grid, write_video
from bila_sim.world import render
from bila_sim.world.physics import TIMESTEP

SPEED = 0.5
"""Playback speed relative to simulated time: 0.5 plays a 1.5 s placement in 3 s."""
CLIP_FORMAT = 2
"""Bumped when clips change, so that a site's cached clips are made again."""


def clip_steps(steps: int, fps: int = FPS, speed: float = SPEED) -> list[int]:
    """The physics steps (0 .. ``steps`` - 1) whose frames make a clip at ``fps`` played at ``speed``,
    the last step always included."""
    if fps < 1 or not 0.01 <= speed <= 100:
        raise ConfigError(f"a clip needs fps >= 1 and speed in [0.01, 100] (got fps={fps}, speed={speed})")
    return step_grid(steps, max(1, round(speed / (fps * TIMESTEP))))


def annotate(frame: np.ndarray, step: int, episode: EpisodeRecord) -> np.ndarray:
    """``frame`` (at physics ``step``) with a bar under it: the simulated time and what has happened by then."""
    state = []
    if 0 <= episode.release_step <= step:
        state.append("released")
    if 0 <= episode.first_hit_step <= step:
        state.append("hit")
    text = f"{step * TIMESTEP:.2f} s" + (f"  {', '.join(state)}" if state else "  moving in")
    return label(frame, text)


def episode_frames(episode: EpisodeRecord, frames: dict[int, np.ndarray], steps: Sequence[int]) -> list[np.ndarray]:
    """The annotated frames of ``steps`` in order (those the replay reached), for `write_video`."""
    missing = [s for s in steps if s not in frames]
    if len(missing) == len(steps):
        raise BilaError(f"the replay of episode {episode.index} rendered none of the clip's frames")
    return [annotate(frames[s], s, episode) for s in steps if s in frames]


def episode_clip(data_dir: str | Path, index: int, out: str | Path, fps: int = FPS,
                 speed: float = SPEED) -> tuple[ClipInfo, ReplayReport]:
    """Re-simulate stored episode ``index`` and write its clip to ``out`` (``.webm`` or ``.mp4``)."""
    require_av()  # before the replay, not after it
    record = DatasetDir(data_dir).record(index)
    steps = clip_steps(record.steps, fps, speed)
    report, frames = replay_frames(data_dir, index, steps)
    return write_video(episode_frames(record, frames, steps), out, fps), report


def recorded_clip(data_dir: str | Path, index: int, out: str | Path, recording: str | Path, fps: int = FPS,
                  speed: float = SPEED) -> tuple[ClipInfo, RecordingInfo]:
    """`episode_clip` and the episode's Rerun recording ``recording`` (``.rrd``) from one replay
    (`bila_sim.report.rerun.record_replay`); the recording keeps the clip's frames about `FRAME_EVERY` steps apart."""
    require_av()
    check_recording_path(recording)
    require_rerun()
    record = DatasetDir(data_dir).record(index)
    steps = clip_steps(record.steps, fps, speed)
    stride = steps[1] - steps[0] if len(steps) > 1 else 1
    logged = steps[::max(1, round(FRAME_EVERY / stride))]
    info, frames = record_replay(data_dir, index, recording, steps, logged)
    return write_video(episode_frames(record, frames, steps), out, fps), info


def _clip_job(job: tuple[str, int, str, str | None, int, float, dict]) -> tuple[int, bool, bool]:
    """One clip (and its recording, when one is asked for); its side file says what it was made from, the
    replay's verdict and whether a recording was made with it."""
    data_dir, index, out, recording, fps, speed, meta = job
    if recording is None:
        agrees = episode_clip(data_dir, index, out, fps, speed)[1].agrees
    else:
        agrees = recorded_clip(data_dir, index, out, recording, fps, speed)[1].agrees
    recorded = recording is not None
    write_text(Path(out).with_suffix(".json"), json.dumps({**meta, "agrees": agrees, "recording": recorded}))
    return index, agrees, recorded


def _dataset_key(data: DatasetDir) -> str:
    return hashlib.sha256(json.dumps([s["sha256"] for s in data.manifest["shards"]]).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class RenderedClips:
    """What `render_clips` made and found."""

    agrees: dict[int, bool]
    """Whether each episode's replay agreed with its record."""
    rendered: int
    """Clips rendered now (the others were current and reused)."""
    recordings: frozenset[int]
    """The episodes whose Rerun recording is in the recordings folder, made with their current clip."""


def render_clips(data_dir: str | Path, indices: Sequence[int], folder: Path, workers: int = 1, fps: int = FPS,
                 speed: float = SPEED, progress: bool = True, recordings: Path | None = None) -> RenderedClips:
    """Clips ``folder/K.webm`` of episodes ``indices``, reusing the ones made from this dataset with these
    settings; with ``recordings``, each clip's replay also writes the Rerun recording ``recordings/K.rrd``
    (a current clip without one is made again)."""
    data = DatasetDir(data_dir)
    meta = {"format": CLIP_FORMAT, "dataset": _dataset_key(data), "fps": fps, "speed": speed}
    agrees: dict[int, bool] = {}
    recorded: set[int] = set()
    jobs = []
    if recordings is not None:
        recordings.mkdir(exist_ok=True)
    for k in indices:
        clip, side = folder / f"{k}.webm", folder / f"{k}.json"
        rrd = recordings / f"{k}.rrd" if recordings is not None else None
        try:
            known = json.loads(side.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            known = {}
        has_recording = rrd is not None and bool(known.get("recording")) and rrd.exists()
        if clip.exists() and {key: known.get(key) for key in meta} == meta and (rrd is None or has_recording):
            agrees[k] = bool(known.get("agrees"))
            if has_recording:
                recorded.add(k)
        else:
            jobs.append((str(data.path), int(k), str(clip), str(rrd) if rrd else None, fps, speed, meta))
    if jobs:
        require_av()
    bar = tqdm(total=len(jobs), unit="clip", desc="rendering clips", disable=not progress or not jobs)

    def take(k: int, ok: bool, with_recording: bool) -> None:
        agrees[k] = ok
        if with_recording:
            recorded.add(k)
        bar.update(1)

    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            take(*_clip_job(job))
    else:
        # As in generation: fork is fastest, but not once this process holds a GL context.
        fork = sys.platform.startswith("linux") and not render.has_gl_context()
        with mp.get_context("fork" if fork else "spawn").Pool(min(workers, len(jobs))) as pool:
            for result in pool.imap_unordered(_clip_job, jobs):
                take(*result)
    bar.close()
    return RenderedClips(agrees, len(jobs), frozenset(recorded))
