"""Footprint geometry and bounded rejection sampling."""

import time
from dataclasses import replace

import numpy as np
import pytest

from bila_sim.errors import SceneSamplingError
from bila_sim.world import catalog
from bila_sim.world.furniture import destination_surfaces
from bila_sim.world.layout import GAP, corners, rectangles_overlap, sample_layout


def test_rectangle_overlap():
    a = corners(0.0, 0.0, 0.0, (0.1, 0.05))
    assert rectangles_overlap(a, corners(0.15, 0.0, 0.0, (0.1, 0.05)))
    assert not rectangles_overlap(a, corners(0.21, 0.0, 0.0, (0.1, 0.05)))
    assert rectangles_overlap(a, corners(0.21, 0.0, 0.0, (0.1, 0.05)), gap=0.02)
    # A square turned 45 degrees reaches further than its half width.
    assert rectangles_overlap(a, corners(0.16, 0.0, np.pi / 4, (0.05, 0.05)))
    assert not rectangles_overlap(a, corners(0.16, 0.0, 0.0, (0.05, 0.05)))


def test_layout_is_inside_and_free_of_overlap():
    surfaces = destination_surfaces(catalog.get_destination("desk"))
    objects = list(catalog.obstacles()[:10])
    placements = sample_layout(objects, surfaces, np.random.default_rng(0))
    quads = [corners(p.x, p.y, p.yaw, (o.size[0] / 2, o.size[1] / 2))
             for p, o in zip(placements, objects, strict=True)]
    s = surfaces[0]
    for q in quads:
        assert np.all(np.abs(q - s.center[:2]) <= np.asarray(s.half) + 1e-9)
    for i in range(len(quads)):
        for j in range(i):
            assert not rectangles_overlap(quads[i], quads[j], GAP * 0.99)


def test_shelf_keeps_tall_objects_off_boards_they_do_not_fit_under():
    shelf = catalog.get_destination("two_board_shelf")
    surfaces = destination_surfaces(shelf)
    lamp = catalog.get_object("desk_lamp")
    tall = replace(lamp, size=(*lamp.size[:2], shelf.clearance))
    assert sample_layout([lamp], surfaces, np.random.default_rng(0))
    with pytest.raises(SceneSamplingError, match="fits on no surface"):
        sample_layout([tall], surfaces, np.random.default_rng(0))


def test_impossible_request_fails_fast_with_a_remedy():
    surfaces = destination_surfaces(catalog.get_destination("side_table"))
    objects = [catalog.get_object("tissue_box")] * 30
    start = time.perf_counter()
    with pytest.raises(SceneSamplingError, match="fewer obstacles"):
        sample_layout(objects, surfaces, np.random.default_rng(0))
    assert time.perf_counter() - start < 5.0  # refused, not searched for


def test_layout_depends_only_on_the_generator():
    surfaces = destination_surfaces(catalog.get_destination("low_table"))
    objects = list(catalog.obstacles()[5:9])
    a = sample_layout(objects, surfaces, np.random.default_rng(7))
    b = sample_layout(objects, surfaces, np.random.default_rng(7))
    c = sample_layout(objects, surfaces, np.random.default_rng(8))
    assert a == b and a != c
