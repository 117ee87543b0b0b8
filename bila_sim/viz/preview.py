"""Pictures for people: labelled images, observation strips and the contact sheet of `bila-sim preview`."""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np

from bila_sim.errors import BilaError
from bila_sim.viz.colours import colorize_depth, colorize_segmentation
from bila_sim.viz.fonts import japanese_font_file
from bila_sim.world import catalog
from bila_sim.world.scene import SceneOptions, sample_scene

LABEL_HEIGHT = 22
"""Height of one line of a caption bar (pixels)."""
_FONT, _SCALE, _THICKNESS, _MARGIN = cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1, 4
_CJK_SIZE = 13
"""Pixel size of non-ASCII text (drawn with IPAexGothic: OpenCV's fonts draw ASCII only)."""


def label(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with a caption bar of ``text`` underneath, wrapped into as many lines as it takes
    (`LABEL_HEIGHT` pixels each) so that nothing is cut off at the right edge.

    ASCII is drawn with OpenCV's font; other text (Japanese) with the IPAexGothic font that
    japanize-matplotlib ships, or, without it, as ASCII with "?" for what cannot be drawn.
    """
    width = image.shape[1]
    font = None if text.isascii() else _cjk_font()
    if font is None:
        text = text.encode("ascii", "replace").decode()
        lines = wrap_pixels(text, width - 2 * _MARGIN, _ascii_width)
    else:
        lines = wrap_pixels(text, width - 2 * _MARGIN, lambda t: int(font.getlength(t)))
    bar = np.full((LABEL_HEIGHT * len(lines), width, 3), 255, np.uint8)
    if font is None:
        for row, line in enumerate(lines):
            cv2.putText(bar, line, (_MARGIN, LABEL_HEIGHT * (row + 1) - 7), _FONT, _SCALE, (0, 0, 0), _THICKNESS,
                        cv2.LINE_AA)
    else:
        from PIL import Image, ImageDraw

        canvas = Image.fromarray(bar)
        draw = ImageDraw.Draw(canvas)
        for row, line in enumerate(lines):
            draw.text((_MARGIN, LABEL_HEIGHT * row + (LABEL_HEIGHT - _CJK_SIZE) // 2 - 1), line, font=font,
                      fill=(0, 0, 0))
        bar = np.asarray(canvas)
    return np.concatenate([image, bar], axis=0)


def _ascii_width(text: str) -> int:
    return cv2.getTextSize(text, _FONT, _SCALE, _THICKNESS)[0][0]


@functools.cache
def _cjk_font():
    """IPAexGothic as a PIL font, or None when japanize-matplotlib (or Pillow) is not installed."""
    path = japanese_font_file()
    if path is None:
        return None
    try:
        from PIL import ImageFont

        return ImageFont.truetype(str(path), _CJK_SIZE)
    except (ImportError, OSError):
        return None


def wrap_pixels(text: str, width: int, measure) -> list[str]:
    """``text`` in lines no wider than ``width`` as ``measure(line)`` (pixels) counts: broken at spaces,
    and inside a word (or a sentence without spaces, such as Japanese) only where it must be. Always at
    least one line (an empty one for empty text)."""
    lines: list[str] = []
    line = ""
    for word in text.split(" "):
        candidate = f"{line} {word}" if line else word
        if measure(candidate) <= width:
            line = candidate
            continue
        if line:
            lines.append(line)
        line = ""
        for char in word:  # a word wider than the line is broken where it overflows
            if line and measure(line + char) > width:
                lines.append(line)
                line = ""
            line += char
    lines.append(line)
    return lines


def observation_strip(obs) -> np.ndarray:
    """RGB | depth | segmentation | target close-up of one `Observation`, side by side."""
    return np.concatenate([obs.rgb, colorize_depth(obs.depth), colorize_segmentation(obs.segmentation),
                           obs.target_rgb], axis=1)


def contact_sheet(seed: int, image_size: int = 224) -> np.ndarray:
    """Six scenes, one per destination type, in six different rooms, for ``seed``.

    Each row shows RGB, depth and segmentation from the head camera and the
    target in the hand, labelled with what is in the scene.
    """
    root = np.random.SeedSequence(seed)
    rooms = np.random.default_rng(root.spawn(1)[0]).permutation(len(catalog.ROOMS))
    rows = []
    for dest, room_index, child in zip(catalog.DESTINATIONS, rooms, root.spawn(len(catalog.DESTINATIONS)),
                                     strict=False):
        room = catalog.ROOMS[room_index]
        scene = sample_scene(np.random.default_rng(child),
                             SceneOptions(room=room.name, destination=dest.name, image_size=image_size))
        try:
            strip = observation_strip(scene.observe())
        finally:
            scene.close()
        names = ", ".join(o.name for o in scene.obstacles)
        text = f"{dest.name} in {room.name}; target {scene.target.name}; obstacles: {names}"
        rows.append(label(strip, text))
    header = label(np.zeros((0, rows[0].shape[1], 3), np.uint8),
                   f"bila_sim preview, seed {seed}: RGB | depth | instance segmentation | target in hand")
    return np.concatenate([header, *rows], axis=0)


def write_png(path: str | Path, rgb: np.ndarray) -> None:
    """Write an RGB image as PNG, refusing paths whose folder does not exist."""
    path = Path(path)
    if not path.parent.is_dir():
        raise BilaError(f"cannot write {path}: folder {path.parent} does not exist; create it first")
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):
        raise BilaError(f"cannot write {path}: OpenCV could not encode it (does it end in .png?)")
