"""Render every baked object alone on a grey plane into one labelled contact sheet.

Usage: ``MUJOCO_GL=egl python tools/asset_sheet.py /tmp/sheet.png [--size 224] [--distance D]``

Each tile is what a 224x224 camera sees from the robot's side (-y), looking
down at 30 degrees; by default the camera is close enough to fill the tile, with
``--distance 1.0`` it shows the object as the head camera does from a metre.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bila_sim.world.assets import attach_object  # noqa: E402
from bila_sim.world.catalog import OBJECTS, ObjectType  # noqa: E402
from bila_sim.world.physics import CONTACT_SOLREF, new_spec  # noqa: E402

COLUMNS = 8
LABEL_HEIGHT = 18


def _tile_model(obj: ObjectType, distance: float | None) -> mujoco.MjModel:
    """A grey floor, a light, the object and a camera aimed at it."""
    spec = new_spec(f"sheet_{obj.name}")
    spec.visual.headlight.ambient = (0.35, 0.35, 0.35)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=(5, 5, 0.01),
                            rgba=(0.55, 0.55, 0.57, 1), solref=CONTACT_SOLREF)
    spec.worldbody.add_light(pos=(0.3, -0.6, 1.2), dir=(-0.25, 0.5, -1.0), castshadow=True)
    body = spec.worldbody.add_body(name="object", quat=(np.cos(0.15), 0, 0, np.sin(0.15)))
    attach_object(spec, body, obj.name, "object")
    reach = distance or 1.6 * max(obj.size) + 0.08
    centre = np.array([0.0, 0.0, obj.size[2] / 2])
    elevation = np.deg2rad(30)
    eye = centre + reach * np.array([0.0, -np.cos(elevation), np.sin(elevation)])
    spec.worldbody.add_camera(name="view", pos=eye, fovy=35.0,
                              xyaxes=(1, 0, 0, 0, np.sin(elevation), np.cos(elevation)))
    return spec.compile()


def render_tile(obj: ObjectType, size: int, distance: float | None) -> np.ndarray:
    """One RGB tile of ``obj`` with its name written underneath."""
    model = _tile_model(obj, distance)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, size, size) as renderer:
        renderer.update_scene(data, camera="view")
        image = renderer.render()
    label = np.full((LABEL_HEIGHT, size, 3), 255, np.uint8)
    cv2.putText(label, obj.name, (3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1,
                cv2.LINE_AA)
    return np.vstack([image, label])


def contact_sheet(size: int, distance: float | None) -> np.ndarray:
    """All objects' tiles in catalogue order, ``COLUMNS`` per row."""
    tiles = [render_tile(obj, size, distance) for obj in OBJECTS]
    blank = np.full_like(tiles[0], 255)
    tiles += [blank] * (-len(tiles) % COLUMNS)
    rows = [np.hstack(tiles[i:i + COLUMNS]) for i in range(0, len(tiles), COLUMNS)]
    return np.vstack(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("output", help="PNG file to write")
    parser.add_argument("--size", type=int, default=224, help="tile edge in pixels")
    parser.add_argument("--distance", type=float, default=None,
                        help="camera distance in metres (default: fit each object)")
    args = parser.parse_args()
    sheet = contact_sheet(args.size, args.distance)
    cv2.imwrite(args.output, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.output} ({sheet.shape[1]}x{sheet.shape[0]})")


if __name__ == "__main__":
    main()
