"""Scores over rollouts (bila_model.chance): hand-computed values on hand-made rollouts."""

from __future__ import annotations

import math

import pytest

from bila_model.chance import (
    EXPECTED_METRICS,
    Forecast,
    best_facts,
    brier_score,
    caption_forecast,
    expected_grounded,
    forecast_scores,
    frequencies,
    leave_one_out,
    log_loss,
    reliability,
)
from bila_model.metrics import GroundTruth, StatedFacts, stated_facts
from bila_sim import ConfigError, Outcome
from bila_sim.language import template_caption

NAMES = {1: "desk", 2: "hand", 3: "forearm", 4: "plastic_bottle", 5: "white_cup", 6: "book"}
HIT = GroundTruth([Outcome("hit", 4, 5, 10, -1, -1), Outcome("tips_over", 5, -1, 20, 0, 0)], NAMES, True)
"""The target hits the cup, which tips over."""
SAFE = GroundTruth([], NAMES, False)


def test_brier_score_and_its_chance_term():
    assert brier_score([0.8, 0.8], [1, 0]) == pytest.approx((0.2 ** 2 + 0.8 ** 2) / 2)
    assert brier_score([0.8, 0.8], [1, 0], [3, 1]) == pytest.approx((3 * 0.04 + 0.64) / 4)
    # one p against rollouts of frequency q = 3/4: (p - q)^2 + q (1 - q)
    assert brier_score([0.5] * 4, [1, 1, 1, 0]) == pytest.approx((0.5 - 0.75) ** 2 + 0.75 * 0.25)


def test_log_loss_is_clipped_so_a_confident_miss_is_finite():
    assert log_loss([0.5], [1]) == pytest.approx(math.log(2))
    assert log_loss([0.0], [1]) == pytest.approx(-math.log(0.01))
    assert log_loss([1.0], [1]) == pytest.approx(-math.log(0.99))


def test_reliability_bins_and_ece():
    curve = reliability([0.05, 0.15, 0.95, 1.0], [0, 1, 1, 0])
    assert [(b.low, b.weight) for b in curve.bins] == [(0.0, 1), (0.1, 1), (0.9, 2)]  # 1.0 is in the last bin
    assert curve.bins[2].predicted == pytest.approx(0.975) and curve.bins[2].observed == 0.5
    assert curve.ece == pytest.approx((0.05 + 0.85 + 2 * 0.475) / 4)
    assert curve.to_dict()["bins"][0] == {"low": 0.0, "high": 0.1, "weight": 1.0, "predicted": 0.05, "observed": 0.0}


def test_probability_scores_refuse_bad_input():
    with pytest.raises(ConfigError, match="0 or 1"):
        brier_score([0.5], [0.5])
    with pytest.raises(ConfigError, match=r"\[0, 1\]"):
        log_loss([1.5], [1])
    with pytest.raises(ConfigError, match="as many"):
        reliability([0.5, 0.5], [1])


def test_forecast_scores_against_two_rollouts():
    forecast = Forecast(0.75, {5: 0.5}, {("white_cup", "tips_over"): 0.5})
    result = forecast_scores({0: [forecast, forecast]}, {0: [HIT, SAFE]})
    assert result.corpus["collision_brier"] == pytest.approx((0.25 ** 2 + 0.75 ** 2) / 2)
    assert result.corpus["collision_ece"] == pytest.approx(0.25)  # one bin: 0.75 forecast, 0.5 observed
    # obstacles 5 (p 0.5, touched in one rollout of two) and 6 (p 0, never touched)
    assert result.corpus["touched_brier"] == pytest.approx(0.25 / 2)
    assert result.corpus["touched_ece"] == pytest.approx(0.0)
    # 3 names (target and obstacles) x 3 major states; only the cup's tipping over is uncertain
    assert result.corpus["consequence_brier"] == pytest.approx(0.25 / 9)
    assert result.per_item["collision_brier"][0] == pytest.approx(0.3125)
    silent = forecast_scores({0: [Forecast(1.0)] * 2}, {0: [HIT, SAFE]})
    assert silent.corpus["touched_brier"] is None and silent.corpus["collision_brier"] == pytest.approx(0.5)
    with pytest.raises(ConfigError, match="not obstacles"):
        forecast_scores({0: [Forecast(1.0, {4: 1.0}, {})]}, {0: [HIT]})
    with pytest.raises(ConfigError, match="one per noisy rollout"):
        forecast_scores({0: [forecast]}, {0: [HIT, SAFE]})


def test_expected_f1_of_a_caption_over_its_rollouts():
    said = StatedFacts(frozenset({"white_cup"}), frozenset({("white_cup", "tips_over")}), True)
    corpus, per_item = expected_grounded({0: [said, said]}, {0: [HIT, SAFE]})
    # right in the rollout where it happens (F1 1), nothing happens in the other (precision 0: F1 0)
    assert per_item["expected_obstacle_f1"][0] == pytest.approx(0.5)
    assert per_item["expected_collision"][0] == pytest.approx(0.5)
    # pooled expected counts (right, said, found, must) = (0.5, 1, 0.5, 0.5): precision 0.5, recall 1
    assert corpus["expected_obstacle_f1"] == pytest.approx(100 * 2 / 3)
    assert corpus["expected_f1"] == pytest.approx(100 * 2 / 3)
    assert corpus["expected_collision"] == pytest.approx(50.0)
    assert tuple(corpus) == EXPECTED_METRICS


def test_a_template_caption_as_read_and_as_a_forecast():
    text = template_caption("en", "plastic_bottle", "white_cup", "tips_over", "obstacle")
    facts = stated_facts(text, "en", HIT.not_obstacles())
    assert facts == StatedFacts(frozenset({"white_cup"}), frozenset({("white_cup", "tips_over")}), True)
    forecast = caption_forecast(facts, NAMES)
    assert forecast.collision == 1.0 and forecast.touched == {5: 1.0}
    assert forecast.consequences == {("white_cup", "tips_over"): 1.0}


def test_the_ceiling_leaves_each_rollout_out():
    truths = [HIT, HIT, SAFE]
    assert frequencies(truths).collision == pytest.approx(2 / 3)
    assert frequencies(truths).touched == {5: pytest.approx(2 / 3)}
    forecasts, captions = leave_one_out(truths)
    assert [f.collision for f in forecasts] == [0.5, 0.5, 1.0]
    assert captions[2] == StatedFacts(frozenset({"white_cup"}), frozenset({("white_cup", "tips_over")}), True)
    assert best_facts([HIT, SAFE]).contact  # a tie counts: at least half
    result = forecast_scores({0: forecasts}, {0: truths})
    assert result.corpus["collision_brier"] == pytest.approx((0.25 + 0.25 + 1.0) / 3)
    with pytest.raises(ConfigError, match="at least 2"):
        leave_one_out([HIT])
