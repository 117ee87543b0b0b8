"""The catalogue: counts, names, the paper's objects, and `bila-sim catalog --json`."""

import json
import subprocess
import sys

import pytest

from bila_sim.errors import UnknownNameError
from bila_sim.language import display_name
from bila_sim.language.ja import lexicon as ja_words
from bila_sim.world import catalog

PAPER_OBJECTS = {
    "plastic_bottle", "apple", "ketchup_container", "wooden_toy_car", "rubiks_cube", "teddy_bear",
    "baby_bottle", "white_cup", "blue_cigarette_box", "camera", "black_soy_sauce_bottle",
    "hourglass", "salt_container",
}


def test_counts_match_the_paper():
    assert len(catalog.ROOMS) == 10
    assert len(catalog.DESTINATIONS) == 6
    assert len(catalog.obstacles()) == 25
    assert len(catalog.targets()) == 14


def test_names_are_unique_and_bilingual():
    names = [e.name for e in (*catalog.ROOMS, *catalog.DESTINATIONS, *catalog.OBJECTS)]
    assert len(names) == len(set(names))
    for name in names:
        ja = display_name(name, "ja")
        assert ja and not ja.isascii(), name
    assert set(ja_words.NAMES) == {*names, "hand", "forearm"}, "the Japanese lexicon names every entry, nothing more"


def test_paper_objects_are_in_the_catalogue():
    assert PAPER_OBJECTS <= {o.name for o in catalog.OBJECTS}


def test_physical_values_are_plausible():
    for obj in catalog.OBJECTS:
        assert all(0.02 <= s <= 0.35 for s in obj.size), obj.name
        assert 0.02 <= obj.mass <= 1.0, obj.name
        assert 0.2 <= obj.friction <= 1.2, obj.name
        assert obj.colors and all(len(c) == 4 and all(0 <= v <= 1 for v in c) for c in obj.colors.values())


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(UnknownNameError) as err:
        catalog.get_object("spoon", "obstacle")
    message = str(err.value)
    assert "spoon" in message and "teddy_bear" in message and "plastic_bottle" not in message
    with pytest.raises(UnknownNameError, match="valid destination names are: desk"):
        catalog.get_destination("bed")


def test_catalog_json_command():
    out = subprocess.run([sys.executable, "-m", "bila_sim.cli", "catalog", "--json"],
                         capture_output=True, text=True, check=True).stdout
    data = json.loads(out)
    assert [len(data[k]) for k in ("rooms", "destinations", "obstacles", "targets")] == [10, 6, 25, 14]
    assert all("name" in e and "name_ja" in e for k in data for e in data[k])
