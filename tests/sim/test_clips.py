"""Clips: the placement re-simulated into a video Chromium plays (PyAV: VP9 WebM, H.264 MP4), and `show --video`."""

import subprocess
import sys

import numpy as np
import pytest

from bila_sim.data import DatasetDir
from bila_sim.errors import BilaError, ConfigError
from bila_sim.report.clips import FPS, SPEED, clip_steps
from bila_sim.viz.video import write_video
from bila_sim.world.physics import TIMESTEP

av = pytest.importorskip("av", reason="clips need PyAV (pip install av)")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True)


def _decode(path) -> tuple[str, list[np.ndarray], float]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
        return stream.codec_context.name, frames, float(container.duration or 0) / 1e6


def test_clip_steps_play_the_whole_placement_in_slow_motion():
    steps = clip_steps(750)
    assert steps[0] == 0 and steps[-1] == 749 and steps == sorted(set(steps))
    stride = steps[1] - steps[0]
    assert abs(stride * TIMESTEP * FPS - SPEED) < 0.05  # each frame advances SPEED / FPS simulated seconds
    assert clip_steps(1) == [0] and clip_steps(750, fps=30, speed=1.0)[1] == 17
    with pytest.raises(ConfigError, match="fps"):
        clip_steps(10, fps=0)


@pytest.mark.parametrize(("suffix", "codec"), [(".webm", "vp9"), (".mp4", "h264")])
def test_frames_round_trip_through_the_encoder(tmp_path, suffix, codec):
    y, x = np.mgrid[0:45, 0:63]  # odd sizes are padded to even ones
    base = np.stack([x * 4, y * 5, np.full_like(x, 128)], axis=-1).astype(np.uint8)
    frames = []
    for i in range(12):  # a white square moving right over a gradient
        frame = base.copy()
        frame[15:30, 4 * i:4 * i + 15] = 255
        frames.append(frame)
    info = write_video(frames, tmp_path / f"c{suffix}", fps=12)
    assert (info.frames, info.width, info.height) == (12, 64, 46) and info.bytes > 0
    name, decoded, seconds = _decode(info.path)
    assert name == codec and len(decoded) == 12 and decoded[0].shape == (46, 64, 3)
    assert abs(seconds - 1.0) < 0.2
    assert np.abs(decoded[5][:45, :63].astype(int) - frames[5]).mean() < 8  # lossy, but the same picture
    assert [p.name for p in tmp_path.iterdir()] == [f"c{suffix}"]  # written under a temporary name, then renamed
    if suffix == ".webm":  # the site's clips: the same frames give the same file (libx264's MP4 need not)
        again = write_video(frames, tmp_path / f"again{suffix}", fps=12)
        assert again.path.read_bytes() == info.path.read_bytes()


def test_bad_video_requests_are_refused(tmp_path):
    frame = np.zeros((16, 16, 3), np.uint8)
    with pytest.raises(ConfigError, match=r"\.webm"):
        write_video([frame], tmp_path / "c.avi")
    with pytest.raises(BilaError, match="does not exist"):
        write_video([frame], tmp_path / "no" / "c.webm")
    with pytest.raises(ConfigError, match="one size"):
        write_video([frame, np.zeros((20, 16, 3), np.uint8)], tmp_path / "c.webm")
    with pytest.raises(ConfigError, match="no frames"):
        write_video([], tmp_path / "c.webm")
    assert not list(tmp_path.iterdir())


def test_show_video_replays_the_stored_episode(tiny_data, tmp_path):
    data = DatasetDir(tiny_data)
    k = data.splits()["caption"]["train"][0]
    record = data.record(k)
    out = tmp_path / "clip.webm"
    done = _cli("show", str(tiny_data), "--episode", str(k), "--video", str(out))
    assert done.returncode == 0, done.stderr
    assert "replay agrees" in done.stdout and str(out) in done.stdout
    name, frames, seconds = _decode(out)
    assert name == "vp9" and len(frames) == len(clip_steps(record.steps))
    assert frames[0].shape == (record.rgb.shape[0] + 22, record.rgb.shape[1], 3)  # the time bar under the image
    assert abs(seconds - len(frames) / FPS) < 0.2
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 2  # things move
    done = _cli("show", str(tiny_data), "--episode", str(k))
    assert done.returncode == 2 and "--video" in done.stderr and done.stderr.count("\n") == 1
