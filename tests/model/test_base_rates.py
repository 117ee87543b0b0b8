"""Base rates: captions that learn nothing, scored by the models' own metrics on a real tiny dataset."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from bila_model.experiments.base_rates import (
    ROWS,
    base_rates,
    base_rates_markdown,
    overlap_obstacle,
    write_base_rates,
)
from bila_sim import ConfigError
from bila_sim.language import template_caption
from bila_sim.language.parse import caption_facts


def test_the_geometric_rule_picks_the_obstacle_under_most_of_the_placement_map():
    segmentation = np.zeros((8, 8), np.int32)
    segmentation[:4, :4], segmentation[4:, 4:] = 5, 6
    placement = np.zeros((8, 8), np.uint8)
    placement[3:6, 3:6] = 200  # one pixel of 5, four of 6
    assert overlap_obstacle(placement, segmentation, {5: "apple", 6: "book"}) == "book"
    assert overlap_obstacle(np.zeros_like(placement), segmentation, {5: "apple", 6: "book"}) is None


def test_the_consequence_is_said_of_whom_it_befalls():
    target = template_caption("en", "plastic_bottle", "white_cup", "rolls", "target")
    obstacle = template_caption("en", "plastic_bottle", "white_cup", "tips_over", "obstacle")
    assert "rolls(plastic_bottle)" in caption_facts(target, "en")
    assert "tips_over(white_cup)" in caption_facts(obstacle, "en")


@pytest.mark.skipif(shutil.which("java") is None, reason="English scores need Java (PTB tokenizer, METEOR)")
def test_base_rates_of_a_real_split(tiny_data, tmp_path):
    result = base_rates(tiny_data, "caption_mixed", "test", progress=False)
    assert result["episodes"] > 0
    for lang in ("en", "ja"):
        rows = result["scores"][lang]
        assert tuple(rows) == ROWS
        oracle = rows["oracle"]
        assert oracle["grounded_collision"] == 100.0 and oracle["grounded_parsed"] == 100.0
        assert oracle["grounded_obstacle_f1"] == 100.0 and oracle["grounded_consequence_f1"] == 100.0
        assert all(r["CIDEr-D"] <= oracle["CIDEr-D"] for r in rows.values())
    path = write_base_rates(result, tmp_path)
    assert path.name == "base-rates-caption_mixed-test.md"
    assert path.read_text(encoding="utf-8") == base_rates_markdown(json.loads(path.with_suffix(".json").read_text()))
    with pytest.raises(ConfigError, match="no split caption/dev"):
        base_rates(tiny_data, "caption", "dev", progress=False)
