"""An independent truth check of the captions: ``bila-sim validate --independent``.

`bila_sim.language.truth` checks a caption's facts with the definitions that wrote them
(`bila_sim.language.relations`), so it can only find the grammar agreeing with itself.
This module measures the stored episode again with its own code and definitions
(docs/truth.md sets both side by side): footprints from the geoms of the stored MJCF at
its settled state, boards and their open sides from the furniture's boxes, image
positions from the segmentation, depths from the head camera, order and cause from the
stored outcomes and contacts. It imports none of relations, truth, parse or
`bila_sim.world.view`; of the grammar, only the splitting of fact strings.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np

from bila_sim.data.shards import DatasetError, EpisodeRecord
from bila_sim.facts import (
    DESTINATION_ID,
    FIRST_OBSTACLE_ID,
    FOREARM_ID,
    HAND_ID,
    INTERACTIONS,
    OUTCOME_KINDS,
    STATES,
    TARGET_ID,
    Outcome,
)
from bila_sim.language.fact_strings import split_fact, split_order_fact
from bila_sim.world.assets import ASSET_DIR, MESH_DIR
from bila_sim.world.catalog import get_destination, get_object

FALSE, DOUBTFUL, TRUE = 0, 1, 2
VERDICTS = ("false", "doubtful", "true")
"""Verdict names by rank: a conjunction takes the lowest of its parts, a choice the highest."""

EDGE_TRUE, EDGE_DOUBTFUL = 0.05, 0.08
"""'At the edge': footprint to the nearest open side of its board (m), true up to, doubtful up to."""
NEXT_TRUE, NEXT_DOUBTFUL = 0.08, 0.12
"""'Next to': horizontal gap between the two footprints (m), true up to, doubtful up to."""
NEXT_NEARER = 0.03
"""'N next to B' is false when a third footprint is nearer to N's than B's is by more than this (m)."""
BETWEEN_SPAN, BETWEEN_LINE, BETWEEN_SLACK = (0.1, 0.9), 0.08, 0.02
"""'N between A and B': N's centre projects inside this part of the segment from A to B and lies within
BETWEEN_LINE (m) of the line; doubtful within BETWEEN_SLACK (m) of either limit."""
IMAGE_MARGIN = 8.0
"""Left and right: image distance (px) between the two centroids inside which it is doubtful."""
DEPTH_MARGIN = 0.03
"""Behind, in front, near, far: camera depth difference (m) inside which it is doubtful."""
CAUSE_RATIO = 5.0
"""'P so Q' is false when another contact of Q's subject by Q's step had this many times P's impulse."""
SIZE_RATIO = 2.0
"""'Small' / 'big': measured volume this factor below / above every other type's (doubtful short of it)."""
SUPPORT_GAP = 0.02
"""An object rests on the board whose top is at most this far (m) below its lowest point."""
MIN_MASK_PIXELS = 20
"""With fewer visible pixels, an object's image position is its projected centre, not its mask's centroid."""
PROBE_OUT, PROBE_UP = 0.005, 0.05
"""A board's side is closed when points this far (m) outside it and above its top lie inside a panel."""
MAJOR = ("tips_over", "falls_off", "rolls", "knocks")
"""Outcome kinds of an obstacle that some caption of each language must state."""
ORDER_CODES = ("first", "other", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth")
"""Locator codes that say in which order an instance was mentioned, not where it is."""
RELATIONS = ("behind", "front", "left_of", "right_of", "next_to")
_ARITY = {**dict.fromkeys(RELATIONS, 2), "between": 3, "ref": 2, "edge": 1, "board": 2, "hard": 2, "light": 2,
          "colour": 2, "material": 2, "size": 2, "place": 2, "safe": 1, "clear": 2}
"""Every fact kind besides outcomes and order facts, with its number of arguments."""
_AGENTS = {"hand": HAND_ID, "forearm": FOREARM_ID}
_EXTREME = {"left": "left_of", "right": "right_of", "near": "front", "far": "behind"}
"""A locator among the instances of one type, as the relation it bears to every other one."""


@dataclass(frozen=True)
class Judged:
    """A verdict (`FALSE`, `DOUBTFUL`, `TRUE`) and what was measured, for the report."""

    verdict: int
    measured: str


def worst(*parts: Judged) -> Judged:
    """A conjunction: the lowest verdict (the first of equals, so the relation's measure is kept)."""
    return min(parts, key=lambda j: j.verdict)


def best(choices: Iterable[Judged], none: str) -> Judged:
    """A choice among denotations: the highest verdict; false, saying ``none``, without a choice."""
    return max(choices, key=lambda j: j.verdict, default=Judged(FALSE, none))


def _sided(value: float, margin: float, measured: str) -> Judged:
    """True at ``margin`` or beyond, false at ``-margin`` or beyond, doubtful in between."""
    return Judged(TRUE if value >= margin else FALSE if value <= -margin else DOUBTFUL, measured)


# ---- geometry ---------------------------------------------------------------------------------

_K = np.arange(256) + 0.5
_SPHERE = np.stack([np.sqrt(1 - (1 - _K / 128) ** 2) * np.cos(np.pi * (1 + 5 ** 0.5) * _K),
                    np.sqrt(1 - (1 - _K / 128) ** 2) * np.sin(np.pi * (1 + 5 ** 0.5) * _K), 1 - _K / 128], axis=1)
"""256 unit vectors spread evenly (a Fibonacci sphere): a round geom's surface to within 0.5 %."""
_RING = np.stack([np.cos(np.arange(64) * np.pi / 32), np.sin(np.arange(64) * np.pi / 32)], axis=1)
_CUBE = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))


def _local_points(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Points of geom ``g``'s surface, in its own frame, whose hull is the geom (to within 0.5 %)."""
    kind, s = model.geom_type[g], model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        start = model.mesh_vertadr[model.geom_dataid[g]]
        return model.mesh_vert[start:start + model.mesh_vertnum[model.geom_dataid[g]]].astype(float)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return _CUBE * s
    if kind in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
        return _SPHERE * (s if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID else s[0])
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return np.concatenate([_SPHERE * s[0] + (0.0, 0.0, h) for h in (-s[1], s[1])])
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return np.concatenate([np.column_stack([_RING * s[0], np.full(len(_RING), h)]) for h in (-s[1], s[1])])
    return model.geom_aabb[g][:3] + _CUBE * model.geom_aabb[g][3:]  # any other type: its bounding box


def _world_points(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    return data.geom_xpos[g] + _local_points(model, g) @ data.geom_xmat[g].reshape(3, 3).T


def convex_hull(points: np.ndarray) -> np.ndarray:
    """The convex hull of 2-D ``points`` (float32, counter-clockwise with y up), as OpenCV gives it."""
    return cv2.convexHull(np.asarray(points, np.float32), clockwise=False).reshape(-1, 2)


def _centroid(hull: np.ndarray) -> np.ndarray:
    """The area centroid of a convex polygon (its vertices' mean when it has no area)."""
    m = cv2.moments(hull)
    return np.array([m["m10"], m["m01"]]) / m["m00"] if m["m00"] > 1e-12 else hull.mean(axis=0).astype(float)


def _inside(polygon: np.ndarray, point: np.ndarray) -> bool:
    return cv2.pointPolygonTest(polygon, (float(point[0]), float(point[1])), False) >= 0


def polygon_gap(p: np.ndarray, q: np.ndarray) -> float:
    """The distance between two convex polygons (0 where they touch or overlap): apart, it is that
    of a vertex of one to the outline of the other."""
    p, q = np.asarray(p, np.float32), np.asarray(q, np.float32)
    if len(p) > 2 and len(q) > 2 and cv2.intersectConvexConvex(p, q)[0] > 0:
        return 0.0
    return max(0.0, min(-cv2.pointPolygonTest(b, (float(x), float(y)), True) for a, b in ((p, q), (q, p))
                        for x, y in a))


@dataclass(frozen=True)
class Solid:
    """One instance's geometry at the settled pose, in the world: its footprint (the convex hull of
    its geoms' horizontal extent, counter-clockwise) and the footprint's centroid (where it stands),
    its lowest point, the centre of its geoms' bounding box (what the camera sees it at) and its
    volume (its extent in its own frame)."""

    footprint: np.ndarray
    middle: np.ndarray
    bottom: float
    centre: np.ndarray
    volume: float


def _solid(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> Solid:
    pts = np.concatenate([_world_points(model, data, g) for g in np.flatnonzero(model.geom_bodyid == body)])
    local = (pts - data.xpos[body]) @ data.xmat[body].reshape(3, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    hull = convex_hull(pts[:, :2])
    return Solid(hull, _centroid(hull), float(lo[2]), (lo + hi) / 2, float(np.prod(np.ptp(local, axis=0))))


@dataclass(frozen=True)
class Board:
    """The top face of one board (index 0 the lowest): its height, its corners (4, 2; counter-clockwise)
    and its open sides, each (a point on it, its outward normal, its name)."""

    index: int
    top: float
    face: np.ndarray
    sides: tuple[tuple[np.ndarray, np.ndarray, str], ...]


def _side_name(outward: np.ndarray) -> str:
    """The furniture's sides in the world: front is -y (the robot's side), left is -x."""
    if abs(outward[0]) > abs(outward[1]):
        return "right" if outward[0] > 0 else "left"
    return "back" if outward[1] > 0 else "front"


def _in_box(model: mujoco.MjModel, data: mujoco.MjData, g: int, point: np.ndarray) -> bool:
    local = data.geom_xmat[g].reshape(3, 3).T @ (point - data.geom_xpos[g])
    return bool(np.all(np.abs(local) <= model.geom_size[g] + 1e-9))


def furniture_boards(model: mujoco.MjModel, data: mujoco.MjData, destination: str) -> list[Board]:
    """The boards of the furniture body: for each board height of ``destination`` in the catalogue, the
    widest box whose top is there; a side is open unless a panel of the furniture rises just outside it."""
    boxes = [g for g in np.flatnonzero(model.geom_bodyid == model.body("destination").id)
             if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    tops = {}
    for g in boxes:
        pts = _world_points(model, data, g)
        top = float(pts[:, 2].max())
        tops[g] = top, convex_hull(pts[np.abs(pts[:, 2] - top) < 1e-6][:, :2])
    boards = []
    for index, height in enumerate(sorted(get_destination(destination).boards)):
        found = [g for g in boxes if abs(tops[g][0] - height) < 1e-3 and len(tops[g][1]) == 4]
        if not found:
            raise DatasetError(f"the stored {destination} has no box whose top is at its board height {height} m")
        g = max(found, key=lambda k: np.ptp(tops[k][1], axis=0).prod())
        sides = []
        face = tops[g][1]
        for a, b in zip(face, np.roll(face, -1, axis=0), strict=True):
            outward = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm(b - a)
            probes = [np.append(a + t * (b - a) + PROBE_OUT * outward, height + PROBE_UP) for t in (0.25, 0.5, 0.75)]
            if not all(any(_in_box(model, data, k, p) for k in boxes if k != g) for p in probes):
                sides.append((a, outward, _side_name(outward)))
        boards.append(Board(index, height, face, tuple(sides)))
    return boards


def settled_scene(record: EpisodeRecord) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The stored scene compiled from its MJCF (meshes from the baked assets), at its settled state."""
    files = set(re.findall(r'\bfile="([^"]+)"', record.model_xml))
    try:
        assets = {f: (ASSET_DIR / MESH_DIR / Path(f).name).read_bytes() for f in files}
        model = mujoco.MjModel.from_xml_string(record.model_xml, assets)
        data = mujoco.MjData(model)
        data.qpos[:] = record.initial_qpos
    except (ValueError, OSError) as error:
        raise DatasetError(f"episode {record.index}: its model_xml does not compile with its initial_qpos "
                           f"({error}); regenerate the dataset") from None
    mujoco.mj_forward(model, data)
    return model, data


# ---- one episode ------------------------------------------------------------------------------


class Episode:
    """One stored episode measured with the checker's own geometry, and its facts judged against it."""

    def __init__(self, record: EpisodeRecord) -> None:
        self.record = record
        model, data = settled_scene(record)
        self.names = {i.id: i.name for i in record.instances}
        self.obstacles = [i.id for i in record.instances if i.role == "obstacle"]
        bodies = {TARGET_ID: "target", **{i: f"obstacle/{i - FIRST_OBSTACLE_ID}" for i in self.obstacles}}
        self.solids = {i: _solid(model, data, model.body(name).id) for i, name in bodies.items()}
        self.boards = furniture_boards(model, data, record.destination)
        self.support = {i: self._support(s) for i, s in self.solids.items()}
        ext = np.asarray(record.head_extrinsics, float)
        self.camera = {i: ext[:3, :3].T @ (s.centre - ext[:3, 3]) for i, s in self.solids.items()}
        self.u = {i: self._image_x(i) for i in self.solids}
        self._facts: dict[str, Judged | None] = {}

    def _support(self, solid: Solid) -> Board | None:
        """The board the solid rests on: the highest below its lowest point under its footprint's centre."""
        under = [b for b in self.boards if b.top <= solid.bottom + SUPPORT_GAP and _inside(b.face, solid.middle)]
        board = max(under, key=lambda b: b.top, default=None)
        return board if board is not None and solid.bottom - board.top <= SUPPORT_GAP else None

    def _image_x(self, i: int) -> float:
        """Where instance ``i`` is across the image (px): its mask's centroid, or its projected
        centre when the head camera shows too little of it."""
        xs = np.nonzero(self.record.segmentation == i)[1]
        if len(xs) >= MIN_MASK_PIXELS:
            return float(xs.mean() + 0.5)
        k, cam = np.asarray(self.record.head_intrinsics, float), self.camera[i]
        return float(k[0, 0] * cam[0] / cam[2] + k[0, 2])

    def denote(self, token: str) -> dict[int, Judged]:
        """The instances an object token may mean, each with how true its locator is of it."""
        name, _, code = token.partition("@")
        if name in _AGENTS:
            return {} if code else {_AGENTS[name]: Judged(TRUE, name)}
        same = [i for i in self.solids if self.names[i] == name]
        said = {i: self.locator(i, code, same) if code else Judged(TRUE, name) for i in same}
        return {i: Judged(j.verdict, f"{token}: {j.measured}" if code else name) for i, j in said.items()}

    def locator(self, i: int, code: str, same: list[int]) -> Judged:
        """How true locator ``code`` is of instance ``i`` (``same``: the instances of its type)."""
        rel, _, arg = code.partition(":")
        if rel == "between" and arg:
            a, _, b = arg.partition("+")
            return best((worst(self.between(i, j, k), dj, dk) for j, dj in self.denote(a).items()
                          for k, dk in self.denote(b).items() if len({i, j, k}) == 3), f"no {a} and {b} to be between")
        if arg:
            return best((worst(self.relation(rel, i, j), d) for j, d in self.denote(arg).items() if j != i),
                         f"{arg} names nothing else in the scene")
        if code in _EXTREME:
            others = [j for j in same if j != i]
            if not others:
                return Judged(DOUBTFUL, "no other of its type to compare with")
            return worst(*(self.relation(_EXTREME[code], i, j) for j in others))
        if code == "edge":
            return self.edge(i)
        if code in ("upper", "lower"):
            return self.board(i, code)
        if code in ORDER_CODES:
            return Judged(TRUE if len(same) >= 2 else FALSE, f"{len(same)} of its type")
        return Judged(FALSE, f"unknown locator {code!r}")

    def denoted(self, token: str) -> Judged:
        """A locator fact: as true as the best of the instances its token may mean."""
        return best(self.denote(token).values(), f"{token.partition('@')[0]} names nothing in the scene")

    def relation(self, rel: str, i: int, j: int) -> Judged:
        """How true ``i rel j`` is: left / right across the image, behind / in front by camera depth."""
        if not {i, j} <= self.solids.keys():
            return Judged(FALSE, "not an object of the scene")
        if rel in ("left_of", "right_of"):
            dx = (self.u[j] - self.u[i]) * (1 if rel == "left_of" else -1)
            return _sided(dx, IMAGE_MARGIN, f"{dx:+.1f} px the claimed way")
        if rel in ("behind", "front"):
            dz = (self.camera[i][2] - self.camera[j][2]) * (1 if rel == "behind" else -1)
            return _sided(dz, DEPTH_MARGIN, f"{dz:+.3f} m of depth the claimed way")
        if rel == "next_to":
            return self.next_to(i, j)
        return Judged(FALSE, f"unknown relation {rel!r}")

    def gap(self, i: int, j: int) -> float:
        return polygon_gap(self.solids[i].footprint, self.solids[j].footprint)

    def next_to(self, i: int, j: int) -> Judged:
        board = self.support[i]
        if board is None or self.support[j] is not board:
            return Judged(FALSE, "not on the same board")
        g = self.gap(i, j)
        for c in self.obstacles:
            if c not in (i, j) and self.support[c] is board and (gc := self.gap(i, c)) < g - NEXT_NEARER:
                return Judged(FALSE, f"gap {g:.3f} m, but {self.names[c]} is {gc:.3f} m from it")
        return Judged(TRUE if g <= NEXT_TRUE else DOUBTFUL if g <= NEXT_DOUBTFUL else FALSE, f"gap {g:.3f} m")

    def between(self, i: int, a: int, b: int) -> Judged:
        """Whether ``i``'s footprint centre projects inside the middle of the segment between ``a``'s
        and ``b``'s (`BETWEEN_SPAN`) and lies near that line (`BETWEEN_LINE`)."""
        if not {i, a, b} <= self.solids.keys():
            return Judged(FALSE, "not objects of the scene")
        ci, ca, cb = (self.solids[k].middle for k in (i, a, b))
        length = float(np.linalg.norm(cb - ca))
        if length < 1e-6:
            return Judged(FALSE, "the two ends coincide")
        (ax, ay), (nx, ny) = cb - ca, ci - ca
        along, off = float(ax * nx + ay * ny) / length, abs(float(ax * ny - ay * nx)) / length
        inside = min(along - BETWEEN_SPAN[0] * length, BETWEEN_SPAN[1] * length - along)
        return worst(_sided(inside, BETWEEN_SLACK, f"at {along / length:.2f} of the way"),
                      _sided(BETWEEN_LINE - off, BETWEEN_SLACK, f"{off:.3f} m off the line"))

    def edge(self, i: int) -> Judged:
        """From ``i``'s footprint to the nearest open side of its board (0 where it is over it)."""
        board, pts = self.support[i], self.solids[i].footprint
        if board is None:
            return Judged(FALSE, "rests on no board")
        d, side = min(((max(0.0, float(((point - pts) @ out).min())), name) for point, out, name in board.sides),
                      default=(float("inf"), "open"))
        return Judged(TRUE if d <= EDGE_TRUE else DOUBTFUL if d <= EDGE_DOUBTFUL else FALSE, f"{d:.3f} m from the "
                      f"{side} edge")

    def board(self, i: int, code: str) -> Judged:
        board = self.support[i]
        if board is None:
            return Judged(FALSE, "rests on no board")
        if len(self.boards) < 2:
            return Judged(DOUBTFUL, "the furniture has one board")
        want = len(self.boards) - 1 if code == "upper" else 0
        return Judged(TRUE if board.index == want else FALSE, f"on board {board.index} (top {board.top:.2f} m)")

    def matches(self, fact: str) -> list[tuple[Outcome, Judged]]:
        """The stored outcomes an outcome fact may mean (same kind, denoted subject and, for an
        interaction, object), each with how true its naming is of it."""
        kind, args = split_fact(fact)
        if kind not in OUTCOME_KINDS or len(args) != (1 if kind in STATES else 2):
            return []
        subjects, objects = self.denote(args[0]), self.denote(args[1]) if kind not in STATES else {}
        return [(o, worst(subjects[o.subject], objects.get(o.object, subjects[o.subject])))
                for o in self.record.outcomes
                if o.kind == kind and o.subject in subjects and (kind in STATES or o.object in objects)]

    def happened(self, fact: str) -> Judged:
        return best((Judged(d.verdict, f"outcome at step {o.step}" if d.verdict == TRUE else d.measured)
                      for o, d in self.matches(fact)), "no such outcome is stored")

    def ordered(self, word: str, p: str, q: str) -> Judged:
        """``then``: whether Q happened after P (at the same step: doubtful); ``so``: `caused`."""
        def later(a: Outcome, b: Outcome) -> Judged:
            return _sided(b.step - a.step, 0.5, f"P at step {a.step}, Q at step {b.step}")
        judge = later if word == "then" else self.caused
        return best((worst(judge(a, b), da, db) for a, da in self.matches(p) for b, db in self.matches(q)),
                     f"no stored outcomes {p} and {q}")

    def caused(self, p: Outcome, q: Outcome) -> Judged:
        """Whether the stored contacts bear out that interaction ``p`` caused ``q``: ``p``'s pair touched
        by ``q``'s step, and no other contact of ``q``'s subject by then (but with the furniture or the
        room) was `CAUSE_RATIO` times harder than the hardest of them."""
        if q.step < p.step:
            return Judged(FALSE, f"Q at step {q.step} before P at step {p.step}")
        pair = {p.subject, p.object}
        if p.kind not in INTERACTIONS or q.subject not in pair:
            return Judged(FALSE, "P is no contact of Q's subject")
        before = [e for e in self.record.events if e.onset <= q.step and q.subject in (e.a, e.b)]
        own = max((e.impulse for e in before if {e.a, e.b} == pair), default=None)
        if own is None:
            return Judged(FALSE, f"P's contact began after Q (step {q.step})")
        others = [e for e in before if {e.a, e.b} != pair and DESTINATION_ID not in (e.a, e.b) and min(e.a, e.b) > 0]
        other = max(others, key=lambda e: e.impulse, default=None)
        if other is not None and other.impulse > CAUSE_RATIO * own:
            return Judged(FALSE, f"P's contact {own:.3f} N s, but {self.names.get(other.a, other.a)} with "
                                 f"{self.names.get(other.b, other.b)} {other.impulse:.3f} N s")
        return Judged(TRUE, f"P's contact {own:.3f} N s, the hardest other {other.impulse if other else 0:.3f} N s")

    def catalogue(self, attribute: str, token: str, value: str) -> Judged:
        """Colour or material as the catalogue has it (nothing in the record measures them)."""
        said = getattr(get_object(token.partition("@")[0]), attribute)
        return best((worst(Judged(TRUE if said == value else FALSE, f"the catalogue says {said!r}"), d)
                      for d in self.denote(token).values()), f"{token} names nothing in the scene")

    def size(self, token: str, word: str) -> Judged:
        """'small' / 'big': measured volume against every other type's largest / smallest instance."""
        def judge(i: int) -> Judged:
            mine = self.solids[i].volume
            rest = [s.volume for k, s in self.solids.items() if self.names[k] != self.names[i]]
            ratio = (min(rest) / mine if word == "small" else mine / max(rest)) if rest else 0.0
            return Judged(TRUE if ratio >= SIZE_RATIO else DOUBTFUL if ratio > 1 else FALSE, f"{ratio:.2f} times")
        return best((worst(judge(i), d) for i, d in self.denote(token).items()), f"{token} names nothing here")

    def place(self, token: str, where: str) -> Judged:
        """The destination and board (upper: the highest, lower: the lowest) the record places the target on."""
        destination, _, code = where.partition(":")
        n, board = len(self.boards), self.record.placement_surface
        said = {"upper": n - 1, "lower": 0}.get(code, -1) if code and n > 1 else -1 if code else board
        ok = destination == self.record.destination and TARGET_ID in self.denote(token) and said == board
        return Judged(TRUE if ok else FALSE, f"placed on board {board} of {n} of the {self.record.destination}")

    def untouched(self, i: int | None) -> Judged:
        """Whether obstacle ``i`` (None: every obstacle) is untouched by the robot and the target: false
        with a stored hit or lands_on outcome, doubtful with a stored contact alone."""
        if any(o.kind in ("hit", "lands_on") and i in (None, o.object) for o in self.record.outcomes):
            return Judged(FALSE, "a stored hit or lands_on outcome")
        agents, touched = {TARGET_ID, HAND_ID, FOREARM_ID}, set(self.obstacles) if i is None else {i}
        if any({e.a, e.b} & agents and {e.a, e.b} & touched for e in self.record.events):
            return Judged(DOUBTFUL, "a stored contact with the robot or the target")
        return Judged(TRUE, "no contact")

    def safe(self, token: str) -> Judged:
        return worst(self.untouched(None), Judged(TRUE if TARGET_ID in self.denote(token) else FALSE, token))

    def clear(self, token: str, obstacle: str) -> Judged:
        return worst(best((worst(self.untouched(i), d) for i, d in self.denote(obstacle).items()),
                            f"{obstacle} names nothing in the scene"), self.safe(token))

    def _judge(self, kind: str, args: list[str]) -> Judged | None:
        if kind in OUTCOME_KINDS:
            return self.happened(f"{kind}({','.join(args)})")
        if kind not in _ARITY:
            return None
        if len(args) != _ARITY[kind]:
            return Judged(FALSE, f"{len(args)} arguments, {kind} takes {_ARITY[kind]}")
        if kind in (*RELATIONS, "between", "ref", "board", "edge"):
            code = {"ref": args[-1], "board": args[-1], "edge": "edge"}.get(kind, f"{kind}:{'+'.join(args[1:])}")
            return self.denoted(f"{args[0]}@{code}")
        if kind in ("hard", "light"):  # the degree is not re-measured: the interaction it qualifies is
            return best((self.happened(f"{k}({args[0]},{args[1]})") for k in ("hit", "knocks")), "")
        if kind in ("colour", "material"):
            return self.catalogue(kind, *args)
        return getattr(self, kind)(*args)

    def check(self, fact: str) -> Judged | None:
        """The verdict of one canonical fact (None: a kind this checker does not know), cached."""
        if fact not in self._facts:
            order = split_order_fact(fact)
            if order is None:
                self._facts[fact] = self._judge(*split_fact(fact))
            else:
                self._facts[fact] = self.ordered(*order)
        return self._facts[fact]


def unstated_majors(record: EpisodeRecord) -> list[tuple[str, str]]:
    """(language, outcome fact) of every major outcome of an obstacle (`MAJOR`) that no caption of that
    language states with the same kind and subject type (and, for knocks, object type)."""
    names = {i.id: i.name for i in record.instances}
    stated: dict[str, set[tuple[str, ...]]] = {}
    for caption in record.captions:
        said = stated.setdefault(caption.lang, set())
        for fact in caption.facts:
            order = split_order_fact(fact)
            for kind, args in map(split_fact, order[1:] if order else (fact,)):
                said.add((kind, *(a.partition("@")[0] for a in args)))
    found = []
    for o in record.outcomes:
        if o.kind in MAJOR and o.subject >= FIRST_OBSTACLE_ID:
            said = (o.kind, names[o.subject], *([names[o.object]] if o.kind == "knocks" else []))
            found += [(lang, f"{said[0]}({','.join(said[1:])})") for lang in stated if said not in stated[lang]]
    return found


# ---- the report -------------------------------------------------------------------------------


@dataclass
class Tally:
    """The claims of one fact kind by verdict (``unchecked``: a kind this checker does not know)."""

    claims: int = 0
    true: int = 0
    doubtful: int = 0
    false: int = 0
    unchecked: int = 0


@dataclass(frozen=True)
class Finding:
    """A false or doubtful claim, or an unstated major outcome: where, and what was measured."""

    episode: int
    lang: str
    text: str
    fact: str
    verdict: str
    measured: str


def _kind(fact: str) -> str:
    return fact.partition("(")[0]


@dataclass
class Report:
    """What `independent_check` found: a `Tally` per fact kind, up to ``examples`` findings of each
    kind and verdict, and the major outcomes checked (once per language) and left unstated."""

    path: Path
    examples: int = 3
    episodes: int = 0
    captions: int = 0
    tallies: dict[str, Tally] = field(default_factory=dict)
    findings: list[Finding] = field(default_factory=list)
    majors: int = 0
    unstated: int = 0

    @property
    def passed(self) -> bool:
        """No claim is false and every major outcome is stated (doubtful claims do not fail)."""
        return not any(t.false for t in self.tallies.values()) and self.unstated == 0

    def _note(self, finding: Finding) -> None:
        """Keep ``finding`` if fewer than ``examples`` of its verdict and kind are kept."""
        if sum(f.verdict == finding.verdict and _kind(f.fact) == _kind(finding.fact)
               for f in self.findings) < self.examples:
            self.findings.append(finding)

    def tally(self, index: int, lang: str, text: str, verdicts: dict[str, Judged | None]) -> None:
        """Count the verdicts of one caption's facts (None: unchecked) of episode ``index``."""
        self.captions += 1
        for fact, judged in verdicts.items():
            tally = self.tallies.setdefault(_kind(fact), Tally())
            tally.claims += 1
            name = "unchecked" if judged is None else VERDICTS[judged.verdict]
            setattr(tally, name, getattr(tally, name) + 1)
            if judged is not None and judged.verdict != TRUE:
                self._note(Finding(index, lang, text, fact, name, judged.measured))

    def add(self, episode: Episode) -> None:
        """Judge every fact of every caption of ``episode``, and check that its major outcomes are stated."""
        record = episode.record
        self.episodes += 1
        for caption in record.captions:
            self.tally(record.index, caption.lang, caption.text, {f: episode.check(f) for f in caption.facts})
        languages = {c.lang for c in record.captions}
        self.majors += len(languages) * sum(o.kind in MAJOR and o.subject >= FIRST_OBSTACLE_ID for o in record.outcomes)
        missing = unstated_majors(record)
        self.unstated += len(missing)
        for lang, fact in missing:
            self._note(Finding(record.index, lang, "", fact, "unstated", "stated by no caption of the language"))
