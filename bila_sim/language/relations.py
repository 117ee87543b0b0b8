"""What a caption may say about where things are and how big they are, from the head camera's view.

Every spatial word a caption uses comes from here, and each is said only when a
person looking at the head camera's image could not disagree: both objects are
visible (`MIN_PIXELS`), and the separation along the axis the word names is
clear (`AXIS_MARGIN`). "Left" and "behind" are the viewer's: they are read from
`bila_sim.facts.Thing.position`, the bounding-box centre in the head camera frame
(x right, y down, z forward). What stands on the board is read on the board:
"next to" and "between" from the objects' footprints (`Thing.footprint` and the
catalogue size: the gap between two footprints, not between two centres that a
tall object lifts towards the camera), "at the edge" from the distance to the
nearest open side of the furniture's top, where the object could fall off
(`Thing.edge_distance`). Each relation has a margin on both sides: where it is
borderline, no caption uses it. docs/truth.md sets these definitions beside
those of the independent check.

Two uses:

* *locators*: a phrase that picks one instance out of several of the same type
  ("the apple on the left", "the nearer of the two apples", "the apple behind
  the book"). `locators` returns only those that hold for this instance and for
  no other instance of its type, so the reference always resolves;
* *modifiers*: the same phrases for an object whose type is unique in the scene,
  said because they are true (they add grounding, not disambiguation).

Locator codes (used in the caption facts, see `bila_sim.language.grammar`):
``left``, ``right``, ``near``, ``far`` (among the instances of one type);
``behind:X``, ``front:X``, ``left_of:X``, ``right_of:X``, ``next_to:X`` (X an
object type that appears once in the scene and is visible); ``between:A+B`` (A,
B two such types, in name order); ``edge`` (at the edge of its board); ``upper``,
``lower`` (the board of a two-board shelf).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from itertools import combinations

import numpy as np

from bila_sim.facts import Thing
from bila_sim.world.assets import outline_at
from bila_sim.world.catalog import get_object

MIN_PIXELS = 150
"""A thing the head camera shows with fewer pixels than this is too hidden to locate."""
AXIS_MARGIN = 0.05
"""Separation (m) along the axis a word names (x for left/right, z for behind/in front). Left and right
must also hold in the image: the bearings (x / z) apart by as much, seen at the farther object's depth
(`across`), since a near object can stand right of a far one in the picture while its x is smaller."""
LATERAL_LIMIT = 0.15
"""'Behind' and 'in front of' need the two objects roughly in line: |dx| below this (m)."""
NEXT_TO = 0.05
"""'Next to': footprints at most this far apart (m) on the same board (a finger's breadth or two),
and every other object's footprint `AXIS_MARGIN` farther."""
NOT_NEXT_TO = 0.12
"""Footprints this far apart (m) are clearly not next to each other (an instance that picks out)."""
EDGE = 0.04
"""'At the edge of the desk': the footprint within this (m) of an open side of the board's top."""
EDGE_CLEAR = 0.10
"""An edge locator picks out one instance only if every other of its type is this far (m) from the edge."""
BETWEEN_SPAN = (0.25, 0.75)
"""'X between A and B': X's footprint centre projects onto the middle half of the segment A-B..."""
BETWEEN_OFFSET = 0.04
"""... within this (m) of the line through A and B..."""
BETWEEN_GAP = 0.10
"""... and its footprint at most this far (m) from each of theirs (nothing else fits in between)."""
SIZE_RATIO = 2.0
"""'Small' / 'big': bounding-box volume at most 1/ratio of every other object's, or ratio times it."""

RELATIONAL = ("behind", "front", "left_of", "right_of", "next_to")


def visible(t: Thing) -> bool:
    """Whether the head camera shows enough of ``t`` to say where it is."""
    return t.pixels >= MIN_PIXELS


def across(a: Thing, b: Thing) -> float:
    """How far right of ``b`` the head camera sees ``a`` (m; negative: left): the lesser of their x apart
    and their bearings apart at the farther one's depth, so that left and right hold in space and in
    the image alike; 0 when the two disagree."""
    dx = a.position[0] - b.position[0]
    if min(a.position[2], b.position[2]) <= 0.0:  # not in front of the camera: no bearing to compare
        return dx
    bearing = (a.position[0] / a.position[2] - b.position[0] / b.position[2]) * max(a.position[2], b.position[2])
    if dx * bearing <= 0:
        return 0.0
    return min(dx, bearing) if dx > 0 else max(dx, bearing)


def holds(relation: str, a: Thing, b: Thing) -> bool:
    """Whether ``a <relation> b`` is clearly true in the head camera's view."""
    if not (visible(a) and visible(b)) or a.board < 0 or b.board < 0:
        return False
    dx = a.position[0] - b.position[0]
    dz = a.position[2] - b.position[2]
    if relation == "left_of":
        return -across(a, b) >= AXIS_MARGIN
    if relation == "right_of":
        return across(a, b) >= AXIS_MARGIN
    if relation == "behind":
        return dz >= AXIS_MARGIN and abs(dx) < LATERAL_LIMIT and a.board == b.board
    if relation == "front":
        return -dz >= AXIS_MARGIN and abs(dx) < LATERAL_LIMIT and a.board == b.board
    if relation == "next_to":
        return a.board == b.board and gap(a, b) <= NEXT_TO
    raise ValueError(f"unknown relation {relation!r}")


@lru_cache(maxsize=4096)
def footprint(t: Thing) -> np.ndarray:
    """The corners (K, 2) of ``t``'s footprint on its board, in the world (m): the convex hull of
    its meshes seen from above (`bila_sim.world.assets.outline`), not its catalogue rectangle."""
    return outline_at(t.name, *t.footprint)


@lru_cache(maxsize=16384)
def gap(a: Thing, b: Thing) -> float:
    """The horizontal gap (m) between two footprints: the least distance from a corner of one to a
    side of the other (footprints never overlap: the layout keeps their rectangles apart)."""
    pa, pb = footprint(a), footprint(b)
    return min(_corner_to_sides(pa, pb), _corner_to_sides(pb, pa))


def _corner_to_sides(points: np.ndarray, poly: np.ndarray) -> float:
    """The least distance from any of ``points`` (P, 2) to any side of polygon ``poly`` (K, 2)."""
    start = poly[None, :, :]
    side = np.roll(poly, -1, axis=0)[None, :, :] - start
    rel = points[:, None, :] - start
    t = np.clip((rel * side).sum(axis=2) / (side * side).sum(axis=2), 0.0, 1.0)
    off = rel - t[:, :, None] * side
    return float(np.sqrt((off * off).sum(axis=2)).min())


def _next_to(a: Thing, b: Thing, things: Sequence[Thing]) -> bool:
    """'a next to b' only when b is a's nearest neighbour by a margin (else 'next to' misleads)."""
    if not holds("next_to", a, b):
        return False
    d = gap(a, b)
    return all(gap(a, c) > d + AXIS_MARGIN for c in things if c.id not in (a.id, b.id) and c.board == a.board)


def between(a: Thing, b: Thing, c: Thing) -> bool:
    """Whether ``a`` stands between ``b`` and ``c`` on one board, all visible (`BETWEEN_SPAN`,
    `BETWEEN_OFFSET`, `BETWEEN_GAP`)."""
    if not (visible(a) and visible(b) and visible(c)) or not a.board == b.board == c.board >= 0:
        return False
    pa, pb, pc = (np.array(t.footprint[:2]) for t in (a, b, c))
    line = pc - pb
    length2 = float((line * line).sum())
    if length2 == 0.0:
        return False
    t = float(((pa - pb) * line).sum()) / length2
    offset = abs(float(line[0] * (pa - pb)[1] - line[1] * (pa - pb)[0])) / float(np.sqrt(length2))
    return (BETWEEN_SPAN[0] <= t <= BETWEEN_SPAN[1] and offset <= BETWEEN_OFFSET
            and gap(a, b) <= BETWEEN_GAP and gap(a, c) <= BETWEEN_GAP)


def _true_relations(a: Thing, things: Sequence[Thing]) -> list[str]:
    """Relational codes ``rel:X`` true of ``a`` against each visible object X of a unique type, and
    ``between:X+Y`` for two such types."""
    counts = _counts(things)
    others = [b for b in things if b.id != a.id and b.board >= 0 and counts[b.name] == 1 and b.name != a.name]
    out = []
    for b in others:
        for rel in RELATIONAL:
            ok = _next_to(a, b, things) if rel == "next_to" else holds(rel, a, b)
            if ok:
                out.append(f"{rel}:{b.name}")
    for b, c in combinations(sorted(others, key=lambda t: t.name), 2):
        if between(a, b, c):
            out.append(f"between:{b.name}+{c.name}")
    return out


def related(code: str, things: Sequence[Thing]) -> tuple[str, list[Thing]]:
    """A relational code's relation and the objects it relates to (``between:A+B``: two)."""
    rel, _, names = code.partition(":")
    return rel, [next(t for t in things if t.name == n) for n in names.split("+")]


def _counts(things: Sequence[Thing]) -> dict[str, int]:
    out: dict[str, int] = {}
    for t in things:
        out[t.name] = out.get(t.name, 0) + 1
    return out


def _board_code(t: Thing, boards: int) -> str | None:
    if boards < 2 or t.board < 0:
        return None
    return "upper" if t.board == boards - 1 else "lower" if t.board == 0 else None


def modifiers(a: Thing, things: Sequence[Thing], boards: int) -> list[str]:
    """Every locator code that is true of ``a`` (an obstacle), whatever the other instances do."""
    if a.board < 0:
        return []
    out = _true_relations(a, things)
    if visible(a) and a.edge_distance < EDGE:
        out.append("edge")
    board = _board_code(a, boards)
    if board is not None:
        out.append(board)
    return out


def locators(a: Thing, things: Sequence[Thing], boards: int) -> list[str]:
    """Locator codes that pick ``a`` out of the instances of its type: true of it, false of the rest."""
    same = [t for t in things if t.name == a.name and t.id != a.id]
    if a.board < 0 or not same or not visible(a):
        return []
    out = []
    z = a.position[2]
    if all(visible(t) and across(t, a) >= AXIS_MARGIN for t in same):
        out.append("left")
    if all(visible(t) and -across(t, a) >= AXIS_MARGIN for t in same):
        out.append("right")
    if all(visible(t) and t.position[2] - z >= AXIS_MARGIN for t in same):
        out.append("near")
    if all(visible(t) and z - t.position[2] >= AXIS_MARGIN for t in same):
        out.append("far")
    for code in _true_relations(a, things):
        rel, others = related(code, things)
        if all(_clearly_not(rel, t, others) for t in same):
            out.append(code)
    if a.edge_distance < EDGE and all(t.edge_distance > EDGE_CLEAR for t in same):
        out.append("edge")
    board = _board_code(a, boards)
    if board is not None and all(_board_code(t, boards) != board for t in same):
        out.append(board)
    return out


def _clearly_not(rel: str, t: Thing, others: list[Thing]) -> bool:
    """Whether ``t rel others`` is clearly false (so the relation picks out another instance, not
    ``t``): ``t`` is visible and on the other side of the object along the relation's axis, well
    apart from it, or (between) nearer to one than `BETWEEN_GAP` allows by a margin."""
    opposite = {"behind": "front", "front": "behind", "left_of": "right_of", "right_of": "left_of"}
    if not visible(t):
        return False
    if rel == "next_to":
        return t.board != others[0].board or gap(t, others[0]) > NOT_NEXT_TO
    if rel == "between":
        return t.board != others[0].board or max(gap(t, o) for o in others) > BETWEEN_GAP + AXIS_MARGIN
    return _loose(opposite[rel], t, others[0])


def _loose(rel: str, t: Thing, b: Thing) -> bool:
    """``t rel b`` along its axis alone (any margin above zero), for the other instances' side."""
    dx = across(t, b)
    dz = t.position[2] - b.position[2]
    return {"left_of": dx < 0, "right_of": dx > 0, "behind": dz > 0, "front": dz < 0}[rel]


def size_word(a: Thing, things: Sequence[Thing]) -> str | None:
    """'small' or 'big' when ``a``'s bounding box is clearly the smallest or largest of the scene's
    objects (types that differ from its own), else None."""
    others = {t.name for t in things if t.name != a.name}
    if not others:
        return None
    volume = _volume(a.name)
    rest = [_volume(n) for n in others]
    if volume * SIZE_RATIO <= min(rest):
        return "small"
    if volume >= SIZE_RATIO * max(rest):
        return "big"
    return None


def _volume(name: str) -> float:
    sx, sy, sz = get_object(name).size
    return sx * sy * sz
