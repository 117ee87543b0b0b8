"""Pictures for people: labelled images, observation strips and the contact sheet of `bila-sim preview`."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from bila_sim.errors import BilaError
from bila_sim.viz.colours import colorize_depth, colorize_segmentation
from bila_sim.world import catalog
from bila_sim.world.scene import SceneOptions, sample_scene

LABEL_HEIGHT = 22


def label(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with a caption bar of ``text`` underneath."""
    bar = np.full((LABEL_HEIGHT, image.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (4, LABEL_HEIGHT - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                cv2.LINE_AA)
    return np.concatenate([image, bar], axis=0)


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
        rows.append(label(strip, text[: int(strip.shape[1] / 7.5)]))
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
