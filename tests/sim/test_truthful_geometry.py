"""Relations, causes and degrees that mean what a person means (issue: captions an independent check finds true).

"At the edge" is measured to the furniture's real open edges, "next to" between
footprints on the board, "between" along the line of two footprints; the cause
of what befalls an object is its strongest push, the robot's hand included;
degree words follow the struck object's jolt; every major outcome is in some
reference; a share of scenes holds two obstacles of one type.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from situations import random_episode, things_of, with_evidence

from bila_sim.episode.events import PoseTracker, derive_outcomes, struck_speed
from bila_sim.facts import HAND_ID, TARGET_ID, ContactEvent, Outcome, Thing
from bila_sim.language import relations
from bila_sim.language.grammar import MAJOR, describe
from bila_sim.language.truth import false_facts
from bila_sim.world import catalog
from bila_sim.world.assets import outline
from bila_sim.world.furniture import board_tops, destination_surfaces
from bila_sim.world.scene import SceneOptions, _choose_obstacles
from bila_sim.world.view import _edge_distance


def _half(name: str) -> float:
    """Half the width (x) of an object's outline seen from above."""
    return float(outline(name)[:, 0].max())


def _thing(i: int, name: str, x: float, y: float, *, cam_z: float | None = None, board: int = 0,
           edge: float = 0.2, yaw: float = 0.0) -> Thing:
    """An obstacle standing at world (x, y); the camera sees it at x right, ``cam_z`` ahead (default y)."""
    return Thing(i, name, (x, 0.1, y if cam_z is None else cam_z), board, edge, 900, (x, y, yaw))


# ---- at the edge ---------------------------------------------------------------------------------


def test_the_edge_is_the_furnitures_open_edge_not_the_workspaces():
    desk = catalog.get_destination("desk")
    scene = SimpleNamespace(destination=desk)
    apple = _half("apple")
    work = destination_surfaces(desk)[0]
    front_of_work = work.center[1] - work.half[1] + apple  # the front row of the obstacle area
    assert _edge_distance(scene, 0, "apple", np.array([0.0, front_of_work]), 0.0) == pytest.approx(0.03, abs=1e-9)
    side_of_work = work.center[0] - work.half[0] + apple  # the workspace's side is 25 cm in from the desk's
    middle = _edge_distance(scene, 0, "apple", np.array([side_of_work, work.center[1]]), 0.0)
    assert middle > 0.2 and middle >= relations.EDGE_CLEAR


def test_a_shelf_board_can_only_be_fallen_off_at_the_front():
    shelf = catalog.get_destination("two_board_shelf")
    top = board_tops(shelf)[0]
    assert top.open_sides == ("front",)
    against_the_side_panel = np.array([top.x[0] + _half("apple") + 0.005, 0.0])
    distance = _edge_distance(SimpleNamespace(destination=shelf), 0, "apple", against_the_side_panel, 0.0)
    assert distance == pytest.approx(-top.y[0] - _half("apple"), abs=1e-9)  # to the front, not the panel


def test_a_turned_teapot_is_as_far_from_the_edge_as_its_outline_not_its_rectangle():
    desk = SimpleNamespace(destination=catalog.get_destination("desk"))
    front = -catalog.get_destination("desk").size[1] / 2
    turned = _edge_distance(desk, 0, "teapot", np.array([0.0, front + 0.12]), np.radians(140))
    sx, sy, _ = catalog.get_object("teapot").size
    rectangle = 0.12 - (abs(np.cos(np.radians(140))) * sy + abs(np.sin(np.radians(140))) * sx) / 2
    assert turned > rectangle + 0.02  # the rectangle's corner is empty: no spout or handle there


def test_edge_is_said_only_well_inside_its_margin():
    things = (_thing(5, "apple", 0.0, 0.0, edge=0.02), _thing(6, "book", 0.4, 0.0, edge=0.06))
    assert "edge" in relations.modifiers(things[0], things, 1)
    assert "edge" not in relations.modifiers(things[1], things, 1)


# ---- next to, between ----------------------------------------------------------------------------


def test_next_to_is_the_gap_between_footprints_not_between_tilted_centres():
    # A tall lamp's centre is lifted towards the camera: 16 cm apart in the camera's plane,
    # but its footprint stands 18 cm from the container's.
    lamp = _thing(5, "desk_lamp", 0.0, 0.0, cam_z=0.0)
    lamp_half, box_half = _half("desk_lamp"), _half("ketchup_container")
    container = _thing(6, "ketchup_container", lamp_half + 0.185 + box_half, 0.0, cam_z=0.0)
    assert relations.gap(lamp, container) == pytest.approx(0.185, abs=1e-6)
    assert "next_to:ketchup_container" not in relations.modifiers(lamp, (lamp, container), 1)
    close = _thing(6, "ketchup_container", lamp_half + 0.03 + box_half, 0.0, cam_z=0.0)
    assert "next_to:ketchup_container" in relations.modifiers(lamp, (lamp, close), 1)


def test_next_to_needs_the_nearest_neighbour_by_a_margin():
    a = _thing(5, "apple", 0.0, 0.0)
    b = _thing(6, "book", _half("apple") + 0.03 + _half("book"), 0.0)
    rival = _thing(7, "vase", -(_half("apple") + 0.04 + _half("vase")), 0.0)
    assert "next_to:book" not in relations.modifiers(a, (a, b, rival), 1)
    assert "next_to:book" in relations.modifiers(a, (a, b), 1)


def test_between_needs_the_line_and_both_neighbours_close():
    a_half, b_half, v_half = (_half(n) for n in ("apple", "book", "vase"))
    apple = _thing(5, "apple", 0.0, 0.0)
    book = _thing(6, "book", -(a_half + 0.04 + b_half), 0.0)
    vase = _thing(7, "vase", a_half + 0.04 + v_half, 0.0)
    assert "between:book+vase" in relations.modifiers(apple, (apple, book, vase), 1)
    aside = _thing(5, "apple", 0.0, 0.10)  # off the line
    assert "between:book+vase" not in relations.modifiers(aside, (aside, book, vase), 1)
    far = _thing(7, "vase", a_half + 0.25 + v_half, 0.0)  # something else would fit in between
    assert "between:book+vase" not in relations.modifiers(apple, (apple, book, far), 1)


def test_between_is_stated_and_true_in_captions():
    half = {n: _half(n) for n in ("apple", "book", "vase")}
    target = Thing(TARGET_ID, "plastic_bottle", (-0.8, 0.0, 0.7), -1, float("inf"), 0, (-0.8, 0.7, 0.0))
    apple = _thing(5, "apple", 0.0, 0.9)
    book = _thing(6, "book", -(half["apple"] + 0.04 + half["book"]), 0.9)
    vase = _thing(7, "vase", half["apple"] + 0.04 + half["vase"], 0.9)
    apple2 = _thing(8, "apple", 0.5, 0.9)
    things = (target, apple, book, vase, apple2)
    outcomes = [Outcome("hit", TARGET_ID, 5, 10, -1, speed=0.2)]
    said = [c for seed in range(40) for c in describe(outcomes, things, "desk", 0, np.random.default_rng(seed))]
    assert any(f.startswith("between(apple,book,vase)") for c in said for f in c.facts)
    for c in said:
        assert false_facts(c.facts, outcomes, things, "desk", 0) == [], c.text


# ---- causes and degrees ----------------------------------------------------------------------------


def _tracker(paths: dict[int, list[tuple[float, float, float]]], every: int = 10) -> PoseTracker:
    """A tracker fed hand-made centre-of-mass paths (upright throughout), one sample per ``every`` steps."""
    ids = sorted(paths)
    tracker = PoseTracker(ids, list(range(len(ids))), ["box"] * len(ids), [0.0] * len(ids))
    for k in range(len(next(iter(paths.values())))):
        data = SimpleNamespace(xipos=np.array([paths[i][k] for i in ids]),
                               xmat=np.tile(np.eye(3).ravel(), (len(ids), 1)))
        tracker.sample(k * every, data)
    return tracker


def test_the_cause_is_the_strongest_push_the_robots_hand_included():
    # The target grazes the stapler (5) at step 10; the hand shoves it at step 40; at step 80
    # the stapler strikes the toy robot (6), which is then pushed away.
    events = [ContactEvent(4, 5, 10, 12, 1.0, (0, 0, 0), 0.2),
              ContactEvent(2, 5, 40, 70, 300.0, (0, 0, 0), 27.0),
              ContactEvent(5, 6, 80, 90, 50.0, (0, 0, 0), 3.0)]
    still = [(0.5, 0.5, 0.05)] * 16
    stapler = [(0.0, 0.0, 0.05)] * 5 + [(0.01 * k, 0.0, 0.05) for k in range(1, 12)]
    robot = [(0.3, 0.0, 0.05)] * 9 + [(0.3 + 0.02 * k, 0.0, 0.05) for k in range(1, 8)]
    outcomes = derive_outcomes(events, _tracker({4: still, 5: stapler, 6: robot}), set())
    knocks = next(o for o in outcomes if o.kind == "knocks")
    assert outcomes[knocks.cause].kind == "hit" and outcomes[knocks.cause].subject == HAND_ID
    assert knocks.evidenced and knocks.impulse == 27.0
    pushed = next(o for o in outcomes if o.kind == "pushed" and o.subject == 6)
    assert outcomes[pushed.cause] == knocks


def test_the_jolt_is_the_struck_objects_speed_change_not_a_long_resting_contact():
    resting = _tracker({5: [(0.0, 0.0, 0.05)] * 20})
    assert struck_speed(resting, 5, 30) == 0.0
    struck = _tracker({5: [(0.0, 0.0, 0.05)] * 5 + [(0.01 * k * k, 0.0, 0.05) for k in range(1, 15)]})
    assert struck_speed(struck, 5, 45) > 0.3  # 1 cm, 4 cm, 9 cm per 20 ms after the onset


# ---- what the references state -------------------------------------------------------------------


def test_every_major_outcome_is_in_some_reference_and_every_order_word_is_true():
    rng = np.random.default_rng(3)
    for episode in range(120):
        outcomes, names = random_episode(rng)
        outcomes = with_evidence(outcomes) if episode % 2 else outcomes
        things = things_of(names, episode)
        captions = describe(outcomes, things, names[1], 0, np.random.default_rng(episode))
        for lang in ("en", "ja"):
            stated = {i for c in captions if c.lang == lang for i in c.stated}
            if any(o.kind in ("hit", "lands_on") for o in outcomes):
                majors = {i for i, o in enumerate(outcomes) if o.kind in MAJOR}
                assert majors <= stated, (lang, outcomes)
        for c in captions:
            assert false_facts(c.facts, outcomes, things, names[1], 0) == [], c.text


def test_a_share_of_scenes_holds_two_obstacles_of_one_type():
    surfaces = destination_surfaces(catalog.get_destination("dining_table"))
    rng = np.random.default_rng(0)
    for share, low, high in ((0.0, 0.0, 0.0), (0.2, 0.15, 0.25), (1.0, 1.0, 1.0)):
        options = SceneOptions(duplicate_share=share, n_obstacles=(2, 6))
        doubled = [len({o.name for o in obstacles}) < len(obstacles)
                   for obstacles in (_choose_obstacles(options, surfaces, rng) for _ in range(800))]
        assert low <= np.mean(doubled) <= high


def test_landing_on_what_it_hit_is_not_told_as_its_consequence_and_joiners_do_not_repeat():
    target = Thing(TARGET_ID, "plastic_bottle", (-0.8, 0.0, 0.7), -1, float("inf"), 0, (-0.8, 0.7, 0.0))
    things = (target, _thing(5, "book", 0.0, 0.9), _thing(6, "vase", 0.4, 0.9), _thing(7, "apple", -0.4, 0.9))
    outcomes = [Outcome("hit", TARGET_ID, 5, 10, -1, speed=0.2), Outcome("lands_on", TARGET_ID, 5, 10, 0, 0, 0.5),
                Outcome("hit", HAND_ID, 6, 30, -1, speed=0.2), Outcome("hit", HAND_ID, 7, 60, -1, speed=0.2)]
    said = [c for seed in range(60) for c in describe(outcomes, things, "desk", 0, np.random.default_rng(seed))]
    assert not any(f.startswith("so(") and "lands_on" in f for c in said for f in c.facts)
    rng, long_ones = np.random.default_rng(5), 0
    for episode in range(150):
        outcomes, names = random_episode(rng)
        for c in describe(with_evidence(outcomes), things_of(names, episode), names[1], 0,
                          np.random.default_rng(episode)):
            long_ones += len(c.stated) >= 4
            if c.lang == "en":
                assert c.text.count(", plus ") <= 1 and c.text.count(", and in addition ") <= 1, c.text
            else:
                assert c.text.count("次に、") <= 1 and c.text.count("それから、") <= 1, c.text
    assert long_ones > 20  # sentences long enough to repeat a joiner


def test_left_and_right_hold_in_the_image_too():
    """Episode 1661 of the schema-4 default preset: a desk lamp near the camera at x 0.229 m, depth 0.557 m,
    and a toy car far at x 0.292 m, depth 0.809 m. Its x is 6.3 cm smaller, but the image shows it right
    of the car (bearings 0.411 and 0.361): neither side may be said. Further apart in the image, it is."""
    def at(i: int, name: str, x: float, z: float) -> Thing:
        return Thing(i, name, (x, 0.0, z), 0, 0.3, 2000, (0.0, 0.0, 0.0))

    lamp, car = at(9, "desk_lamp", 0.229, 0.557), at(5, "wooden_toy_car", 0.292, 0.809)
    assert relations.across(lamp, car) == 0.0
    assert not any(relations.holds(r, lamp, car) or relations.holds(r, car, lamp) for r in ("left_of", "right_of"))
    far_left = at(9, "desk_lamp", 0.10, 0.557)
    assert relations.holds("left_of", far_left, car) and relations.holds("right_of", car, far_left)
    lamps = [lamp, at(13, "desk_lamp", 0.30, 0.90)]  # the second lamp: further right in space, left in the image
    assert "left" not in relations.locators(lamp, [*lamps, car], 1)
