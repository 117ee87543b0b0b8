"""The swept-volume rule: which obstacles the target's box meets on its way in, from the stored depth alone.

A base rate that sees in 3D what the models are given as images. It reads, of one stored
episode: the head camera's depth and segmentation, its intrinsics and extrinsics, the planned
placement (x, y, z, yaw), the target's catalogue size and the destination's approach (from
above for tables, from the front for shelves); nothing of what happened.

1. Back-project every pixel with a finite depth into the world (`scene_points`; depth is along
   the optical axis, pixel centres at +0.5, OpenCV axes, as `bila_sim.world.cameras` stores them),
   each point labelled by its segmentation id.
2. Place the target's bounding box (catalogue size; its origin at the centre of its bottom face,
   turned by the placement's yaw) at the release pose, ``release_height`` (the dataset's
   ``motion.release_height``) above the placement, as `bila_sim.episode.approach_path` ends it.
3. Sweep it back along the approach, `SWEEP_LENGTH` against the direction of motion: up for
   a top approach (the hand comes down from clear of everything), towards the robot (-y) for a
   front approach (the hand comes in level with the board). The swept volume is the convex hull of
   the box at both ends (exact for a straight path).
4. Every obstacle with at least `MIN_POINTS` of its points inside the volume (grown by ``margin``)
   is met; the first met is the one whose points lie farthest back along the path (the box reaches
   them first). The episode is predicted to collide when any obstacle is met.

What it cannot see: the hidden sides of obstacles (only surfaces facing the camera have points,
though an obstacle met at all usually shows its top or its front), the hand and forearm (which
also hit things), and anything that happens after the first contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from bila_sim import FIRST_OBSTACLE_ID, get_destination, get_object

SWEEP_LENGTH = 1.0
"""Metres the box is swept back from its release pose: longer than any workspace, so the start of the
approach is clear of every obstacle whatever the approach."""
MIN_POINTS = 3
"""Points of an obstacle that must lie in the swept volume for it to count as met (one or two pixels at a
silhouette's edge do not make a contact)."""
APPROACHES = {"above": np.array([0.0, 0.0, -1.0]), "front": np.array([0.0, 1.0, 0.0])}
"""The direction the target moves in on its way to the release pose, by destination approach."""


def scene_points(depth: np.ndarray, segmentation: np.ndarray, intrinsics: np.ndarray,
                 extrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) of every pixel with a finite depth and their segmentation ids (N,)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = depth.astype(np.float64)
    ok = np.isfinite(z) & (z > 0)
    k = intrinsics.astype(np.float64)
    x = (u[ok] + 0.5 - k[0, 2]) / k[0, 0] * z[ok]
    y = (v[ok] + 0.5 - k[1, 2]) / k[1, 1] * z[ok]
    camera = np.column_stack([x, y, z[ok], np.ones_like(x)])
    return (camera @ extrinsics.astype(np.float64).T)[:, :3], segmentation[ok].astype(np.int64)


def box_corners(size: tuple[float, float, float], placement: np.ndarray, lift: float) -> np.ndarray:
    """The 8 corners (8, 3) of a box of catalogue ``size`` whose bottom face is centred ``lift`` above
    the placement's (x, y, z), turned by its yaw."""
    sx, sy, sz = size
    x, y, z, yaw = (float(v) for v in placement)
    local = np.array([[dx * sx / 2, dy * sy / 2, dz * sz] for dx in (-1, 1) for dy in (-1, 1) for dz in (0, 1)])
    c, s = np.cos(yaw), np.sin(yaw)
    turned = local @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return turned + np.array([x, y, z + lift])


def swept_inside(points: np.ndarray, corners: np.ndarray, direction: np.ndarray, length: float = SWEEP_LENGTH,
                 margin: float = 0.0) -> np.ndarray:
    """Which ``points`` lie in the volume the box ``corners`` sweeps moving along ``direction`` (a unit
    vector) over the last ``length`` metres to where it is: the convex hull of the box at both ends,
    grown by ``margin`` metres."""
    hull = ConvexHull(np.vstack([corners, corners - length * direction]))
    normals, offsets = hull.equations[:, :3], hull.equations[:, 3]
    return np.all(points @ normals.T + offsets <= margin, axis=1)


@dataclass(frozen=True)
class SweptResult:
    """The obstacles (instance ids) the swept box meets, the first met first, and how many of their points."""

    met: tuple[int, ...]
    points: dict[int, int]

    @property
    def collision(self) -> bool:
        return bool(self.met)

    @property
    def first(self) -> int | None:
        return self.met[0] if self.met else None


def swept_obstacles(depth: np.ndarray, segmentation: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray,
                    placement: np.ndarray, target: str, destination: str, release_height: float,
                    margin: float = 0.0) -> SweptResult:
    """The swept-volume rule of the module doc on one episode's stored fields."""
    points, ids = scene_points(depth, segmentation, intrinsics, extrinsics)
    keep = ids >= FIRST_OBSTACLE_ID
    points, ids = points[keep], ids[keep]
    direction = APPROACHES[get_destination(destination).approach]
    corners = box_corners(get_object(target).size, placement, release_height)
    inside = swept_inside(points, corners, direction, margin=margin) if len(points) else np.zeros(0, bool)
    counts = {int(i): int(n) for i, n in zip(*np.unique(ids[inside], return_counts=True), strict=True)
              if n >= MIN_POINTS}
    end = corners.mean(axis=0)
    back = {i: float(np.max((points[inside & (ids == i)] - end) @ -direction)) for i in counts}
    return SweptResult(tuple(sorted(counts, key=lambda i: (-back[i], i))), counts)
