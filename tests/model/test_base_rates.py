"""Base rates: predictors that learn nothing, scored by the models' own metrics on a real tiny dataset with futures."""

from __future__ import annotations

import json
import shutil

import pytest

from bila_model.chance import CHANCE_METRICS, EXPECTED_METRICS
from bila_model.experiments.base_rates import (
    CAPTION_ROWS,
    ROW_INPUTS,
    ROWS,
    base_rates,
    base_rates_markdown,
    write_base_rates,
)
from bila_model.experiments.rules import HARD_REASONS
from bila_sim import ConfigError, DatasetDir
from bila_sim.language import template_caption
from bila_sim.language.parse import caption_facts


def test_the_consequence_is_said_of_whom_it_befalls():
    target = template_caption("en", "plastic_bottle", "white_cup", "rolls", "target")
    obstacle = template_caption("en", "plastic_bottle", "white_cup", "tips_over", "obstacle")
    assert "rolls(plastic_bottle)" in caption_facts(target, "en")
    assert "tips_over(white_cup)" in caption_facts(obstacle, "en")


def test_every_row_says_what_it_reads():
    assert set(ROW_INPUTS) == set(ROWS) and set(CAPTION_ROWS) < set(ROWS)
    assert all(ROW_INPUTS[row] for row in ROWS)


@pytest.mark.skipif(shutil.which("java") is None, reason="English scores need Java (PTB tokenizer, METEOR)")
def test_base_rates_of_a_real_split(tiny_data, tmp_path):
    result = base_rates(tiny_data, "caption_mixed", "test", progress=False)
    test = DatasetDir(tiny_data).splits()["caption_mixed"]["test"]
    assert result["episodes"] == len(test) > 0
    assert 0 < result["futures"]["episodes"] <= len(test)
    assert result["rows"]["geometric_perceived"]["inputs"].endswith("an image classifier of obstacle crops "
                                                                    "(bila_model.experiments.perceived)")
    assert result["perceived"]["train_split"] == "caption_mixed/train" and result["perceived"]["train_crops"] > 0
    for lang in ("en", "ja"):
        rows = result["scores"][lang]
        assert tuple(rows) == ROWS
        oracle = rows["oracle"]
        assert oracle["grounded_collision"] == 100.0 and oracle["grounded_parsed"] == 100.0
        assert oracle["grounded_obstacle_f1"] == 100.0 and oracle["grounded_consequence_f1"] == 100.0
        assert all(rows[r]["CIDEr-D"] <= oracle["CIDEr-D"] for r in CAPTION_ROWS)
        for row in ("mode_prior", "ceiling"):  # no caption: no n-gram or grounded score
            assert rows[row]["CIDEr-D"] is None and rows[row]["grounded_obstacle_f1"] is None
        assert rows["mode_prior"]["collision_brier"] is not None and rows["mode_prior"]["touched_brier"] is None
        assert all(rows["ceiling"][k] is not None for k in (*CHANCE_METRICS, *EXPECTED_METRICS))
        assert rows["ceiling"]["nominal_collision"] is None  # it forecasts the rollouts, not the stored sample
        for row in CAPTION_ROWS:
            assert all(rows[row][k] is not None for k in EXPECTED_METRICS)
            assert 0 <= rows[row]["collision_brier"] <= 1 and 0 <= rows[row]["collision_ece"] <= 1
        assert set(result["reliability"][lang]["ceiling"]) == {"collision", "touched", "consequence"}
    hard = result["hard"]
    assert hard["size"] == len(hard["episodes"]) and set(hard["episodes"]) <= set(test)
    assert all(set(why) <= set(HARD_REASONS) and why for why in hard["why"].values())
    assert sorted(hard["why"]) == sorted(str(k) for k in hard["episodes"])
    if hard["size"]:
        assert tuple(hard["scores"]["en"]) == ROWS
    path = write_base_rates(result, tmp_path)
    assert path.name == "base-rates-caption_mixed-test.md"
    assert path.read_text(encoding="utf-8") == base_rates_markdown(json.loads(path.with_suffix(".json").read_text()))
    figure = tmp_path / "base-rates-caption_mixed-test-reliability.png"
    assert figure.stat().st_size > 0
    # without futures (a dataset before `bila-sim futures`): no scores over rollouts, no diagram
    result["futures"]["episodes"] = 0
    page = write_base_rates(result, tmp_path).read_text(encoding="utf-8")
    assert "No episode of this split has 2 noisy rollouts" in page and not figure.exists()
    with pytest.raises(ConfigError, match="no split caption/dev"):
        base_rates(tiny_data, "caption", "dev", progress=False)
