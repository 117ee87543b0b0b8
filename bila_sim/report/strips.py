"""The data card's example pictures: a strip of panels per chosen episode, with its title and a caption.

The choice (`pick_examples`) depends on the data only, so the same dataset gives
the same pictures, and a card written again drops the strips it no longer shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from bila_sim.data.shards import EpisodeRecord, ShardReader
from bila_sim.data.summary import EpisodeSummary
from bila_sim.viz import colorize_depth, colorize_segmentation, label, write_png

MAX_PICTURES = 6
PANEL = 112
"""Edge (px) of each picture panel: half the default 224, enough to see the scene, small on disk."""
PANELS = "destination RGB | depth | instance segmentation | target close-up | placement (red) over RGB"


def pick_examples(episodes: Sequence[EpisodeSummary], count: int = MAX_PICTURES) -> list[EpisodeSummary]:
    """A varied handful: one episode per destination, colliding and safe in turn, then the lowest indices.

    Within a destination the lowest index of the wanted kind is taken, so the
    choice depends on the data only.
    """
    chosen: list[EpisodeSummary] = []
    for k, dest in enumerate(sorted({e.destination for e in episodes})):
        of_dest = [e for e in episodes if e.destination == dest]
        wanted = [e for e in of_dest if e.collision == (k % 2 == 0)] or of_dest
        chosen.append(wanted[0])
    chosen += [e for e in episodes if e not in chosen]
    return sorted(chosen[:count], key=lambda e: e.index)


def write_pictures(data_dir: Path, examples: Sequence[EpisodeSummary], folder: Path) -> list[Path]:
    """Write one strip per example into ``folder``; drops strips of episodes no longer shown."""
    folder.mkdir(exist_ok=True)
    paths = [folder / f"episode-{e.index:06d}.png" for e in examples]
    for stale in sorted(set(folder.glob("episode-*.png")) - set(paths)):
        stale.unlink()
    for example, path in zip(examples, paths, strict=True):
        with ShardReader(data_dir / example.shard) as reader:
            episode = reader.record(example.row)
        write_png(path, episode_strip(episode, example))
    return paths


def episode_strip(episode: EpisodeRecord, record: EpisodeSummary) -> np.ndarray:
    """The five panels of an episode side by side, a title line and its first English caption under them."""
    placed = episode.placement_map[..., None] > 0
    overlay = np.where(placed, 0.4 * episode.rgb + [150, 10, 10], 0.4 * episode.rgb).astype(np.uint8)
    panels = [_shrink(episode.rgb), _shrink(colorize_depth(episode.depth)),
              _shrink(colorize_segmentation(episode.segmentation), cv2.INTER_NEAREST),
              _shrink(episode.target_rgb), _shrink(overlay)]
    strip = np.concatenate(panels, axis=1)
    outcome = ", ".join(sorted(set(record.outcomes))) or "no outcome"
    title = (f"episode {record.index}: {record.destination} in {record.room}, target {record.target}; "
             f"{'colliding' if record.collision else 'safe'} ({outcome})")
    english = next((text for lang, text in record.captions if lang == "en"), "(no English caption)")
    for line in [*_wrap(title, strip.shape[1]), *_wrap(english, strip.shape[1])]:
        strip = label(strip, line)
    return strip


def _shrink(image: np.ndarray, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
    return cv2.resize(image, (PANEL, PANEL), interpolation=interpolation)


def _wrap(text: str, width: int) -> list[str]:
    """``text`` (made ASCII: OpenCV's fonts draw nothing else) in lines that fit ``width`` pixels."""
    words = text.encode("ascii", "replace").decode().split()
    lines: list[str] = []
    for word in words:
        candidate = f"{lines[-1]} {word}" if lines else word
        if lines and _text_width(candidate) <= width - 8:
            lines[-1] = candidate
        else:
            lines.append(word)
    return lines


def _text_width(text: str) -> int:
    (w, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
    return w
