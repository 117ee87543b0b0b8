"""Video writing: RGB frames encoded into a file that browsers play, with PyAV.

PyAV ships FFmpeg's libraries in the ``av`` wheel; `write_video` writes WebM
with VP9 (``.webm``, which Chromium and Firefox always decode) or MP4 with
H.264 (``.mp4``). The clips of a stored episode (`bila_sim.report.clips`) are
made with it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bila_sim.errors import BilaError, ConfigError, MissingDependencyError
from bila_sim.files import replacing

FPS = 15
"""Frames per second of a video (and of every clip), unless told otherwise."""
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


def step_grid(steps: int, every: int, last: bool = True) -> list[int]:
    """The physics steps 0 .. ``steps`` - 1 whose frames make a video: every ``every``-th from the first, and,
    with ``last``, the last step even when it is off that grid (a clip ends where the episode does; a LeRobot
    episode keeps every frame at frame_index / fps, so it leaves it out)."""
    if every < 1:
        raise ConfigError(f"a video needs a frame at least every step (got every {every})")
    chosen = list(range(0, max(steps, 1), every))
    return chosen if not last or steps <= 0 or chosen[-1] == steps - 1 else [*chosen, steps - 1]


def muxer_options(suffix: str) -> dict[str, str]:
    """Container options of a ``.webm`` or ``.mp4`` file: bitexact (no random segment ids or creation times, so
    the same frames give the same file); an MP4 writes its index first, to play while loading."""
    return {"fflags": "+bitexact", **({"movflags": "+faststart"} if suffix == ".mp4" else {})}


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
    and renamed when complete (`bila_sim.files.replacing`), so a clip that exists is whole.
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
    count, size, stream = 0, None, None
    # The same frames give the same bytes (the site's clips; the LeRobot export's videos, whichever process
    # encodes them): `muxer_options`, and for libx264 `_options`.
    with (replacing(out, suffix) as tmp,
          av.open(str(tmp), "w", format=suffix[1:], options=muxer_options(suffix)) as container):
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
    return ClipInfo(out, count, count / fps, size[0], size[1], codec, out.stat().st_size)


def _options(codec: str, quality: int, fps: int) -> dict[str, str]:
    """Encoder options: constant quality, fast on one core, a keyframe every second (seekable).

    libx264 runs without its macroblock tree and in one thread, so that the same frames give the same bytes in
    every process: its macroblock tree reads memory it never wrote (under ``MALLOC_PERTURB_=1`` the same frames
    encoded otherwise, and after a replay had rendered in the process, from run to run), and its thread count
    (from the cores) changes its output. It costs about a third more bytes at the same quality."""
    if codec.startswith("libvpx"):
        return {"crf": str(quality), "b": "0", "deadline": "realtime", "cpu-used": "8", "row-mt": "1", "g": str(fps)}
    if codec == "libx264":
        return {"crf": str(max(quality - 10, 0)), "preset": "veryfast", "g": str(fps), "threads": "1",
                "x264-params": "mbtree=0"}
    return {"g": str(fps)}
