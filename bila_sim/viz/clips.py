"""Clips: the frames of a re-simulated placement as a video that browsers play.

Only the before-images of an episode are stored; a clip is made on demand by
replaying the stored plan (`bila_sim.data.browse.episode_clip`, behind
``bila-sim show --video`` and ``bila-sim browse``) and encoding the head
camera's frames here with PyAV (FFmpeg's libraries, shipped in the ``av``
wheel): WebM with VP9 (``.webm``, which Chromium and Firefox always decode) or
MP4 with H.264 (``.mp4``). Frames are shown in slow motion (`SPEED`) with the
simulated time and what has happened so far in a bar under them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bila_sim.errors import BilaError, ConfigError, MissingDependencyError
from bila_sim.viz.preview import label

if TYPE_CHECKING:
    from bila_sim.data import EpisodeRecord

FPS = 15
"""Frames per second of a clip."""
SPEED = 0.5
"""Playback speed relative to simulated time: 0.5 plays a 1.5 s placement in 3 s."""
STEP_SECONDS = 0.002
"""Simulated seconds per physics step (`bila_sim.world.physics`)."""
CODECS = {".webm": ("libvpx-vp9", "libvpx"), ".mp4": ("libx264", "h264", "libopenh264")}
"""Encoders tried, in order, for each container (file suffix)."""


@dataclass(frozen=True)
class ClipInfo:
    """What `write_video` wrote."""

    path: Path
    frames: int
    seconds: float
    width: int
    height: int
    codec: str
    bytes: int


def clip_steps(steps: int, fps: int = FPS, speed: float = SPEED) -> list[int]:
    """The physics steps (0 .. ``steps`` - 1) whose frames make a clip at ``fps`` played at ``speed``,
    the last step always included."""
    if fps < 1 or not 0.01 <= speed <= 100:
        raise ConfigError(f"a clip needs fps >= 1 and speed in [0.01, 100] (got fps={fps}, speed={speed})")
    stride = max(1, round(speed / (fps * STEP_SECONDS)))
    chosen = list(range(0, max(steps, 1), stride))
    if steps > 0 and chosen[-1] != steps - 1:
        chosen.append(steps - 1)
    return chosen


def annotate(frame: np.ndarray, step: int, episode: EpisodeRecord) -> np.ndarray:
    """``frame`` (at physics ``step``) with a bar under it: the simulated time and what has happened by then."""
    state = []
    if 0 <= episode.release_step <= step:
        state.append("released")
    if 0 <= episode.first_hit_step <= step:
        state.append("hit")
    text = f"{step * STEP_SECONDS:.2f} s" + (f"  {', '.join(state)}" if state else "  moving in")
    return label(frame, text)


def episode_frames(episode: EpisodeRecord, frames: dict[int, np.ndarray], steps: Sequence[int]) -> list[np.ndarray]:
    """The annotated frames of ``steps`` in order (those the replay reached), for `write_video`."""
    missing = [s for s in steps if s not in frames]
    if len(missing) == len(steps):
        raise BilaError(f"the replay of episode {episode.index} rendered none of the clip's frames")
    return [annotate(frames[s], s, episode) for s in steps if s in frames]


def require_av():
    """The PyAV module, or a `MissingDependencyError` saying how to install it."""
    try:
        import av
    except ImportError:
        raise MissingDependencyError("clips need PyAV: pip install av (its wheel ships FFmpeg); or browse with "
                                     "--no-clips") from None
    return av


def write_video(frames: Iterable[np.ndarray], out: str | Path, fps: int = FPS, quality: int = 34) -> ClipInfo:
    """Encode RGB ``frames`` (all of one size) into ``out``: ``.webm`` (VP9) or ``.mp4`` (H.264).

    ``quality`` is the encoder's constant-quality level (CRF; lower is better and bigger). Odd sizes
    are padded by a pixel (4:2:0 video needs even ones). The file is written under a temporary name
    and renamed when complete.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in CODECS:
        raise ConfigError(f"cannot write a video to {out}: name it .webm (VP9) or .mp4 (H.264)")
    if not out.parent.is_dir():
        raise BilaError(f"cannot write {out}: folder {out.parent} does not exist; create it first")
    av = require_av()
    codec = next((c for c in CODECS[suffix] if c in av.codecs_available), None)
    if codec is None:
        raise MissingDependencyError(f"this PyAV's FFmpeg has none of the encoders {', '.join(CODECS[suffix])}; "
                                     "install the PyAV wheel from PyPI")
    tmp = out.with_name(f".{out.stem}.tmp{suffix}")
    count, size, stream = 0, None, None
    muxer = {"movflags": "+faststart"} if suffix == ".mp4" else {}  # MP4: the index first, to play while loading
    try:
        with av.open(str(tmp), "w", format=suffix[1:], options=muxer) as container:
            for frame in frames:
                frame = np.ascontiguousarray(frame[..., :3], np.uint8)
                frame = np.pad(frame, ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0)), mode="edge")
                if stream is None:
                    size = (frame.shape[1], frame.shape[0])
                    stream = container.add_stream(codec, rate=fps)
                    stream.width, stream.height = size
                    stream.pix_fmt = "yuv420p"
                    stream.options = _options(codec, quality, fps)
                elif (frame.shape[1], frame.shape[0]) != size:
                    raise ConfigError(f"frame {count} is {frame.shape[1]}x{frame.shape[0]}, the first was "
                                      f"{size[0]}x{size[1]}: a video's frames must all have one size")
                for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                    container.mux(packet)
                count += 1
            if stream is None:
                raise ConfigError(f"no frames to write to {out}")
            for packet in stream.encode():
                container.mux(packet)
        tmp.replace(out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return ClipInfo(out, count, count / fps, size[0], size[1], codec, out.stat().st_size)


def _options(codec: str, quality: int, fps: int) -> dict[str, str]:
    """Encoder options: constant quality, fast on one core, a keyframe every second (seekable)."""
    if codec.startswith("libvpx"):
        return {"crf": str(quality), "b": "0", "deadline": "realtime", "cpu-used": "8", "row-mt": "1", "g": str(fps)}
    if codec == "libx264":
        return {"crf": str(max(quality - 10, 0)), "preset": "veryfast", "g": str(fps)}
    return {"g": str(fps)}
