"""bila_model.experiments: analysis (error categories from the outcome record) and figures (qualitative figures)."""

import json
import random

import numpy as np
import pytest
from PIL import Image
from situations import things_of

from bila_model.experiments.analysis import (
    CATEGORIES,
    OBSTACLE,
    OTHERS,
    OVER_UNDER,
    SERIOUS,
    categorize,
    error_analysis,
    load_ground_truth,
    repeated_clauses,
    run_error_analysis,
    write_error_analysis,
)
from bila_model.experiments.figures import (
    DPI,
    FIGSIZE,
    collision_frame,
    figures_for_runs,
    pick_episodes,
    qualitative_figure,
)
from bila_model.metrics import GroundTruth
from bila_sim.data import DatasetDir, DatasetError, EpisodeRecord
from bila_sim.errors import UnknownNameError
from bila_sim.facts import HAND_ID, TARGET_ID, Outcome
from bila_sim.language.grammar import describe, display_name

NAMES = {1: "desk", 2: "hand", 3: "forearm", 4: "coffee_mug", 5: "bowl", 6: "apple", 7: "white_cup"}
"""A scene: the robot places a coffee mug on a desk holding a bowl, an apple and a white cup."""


def truth(*outcomes: tuple) -> GroundTruth:
    """Ground truth of the scene of `NAMES` with these (kind, subject, object, cause) outcomes."""
    listed = [Outcome(kind, s, o, 10 * i, cause) for i, (kind, s, o, cause) in enumerate(outcomes)]
    return GroundTruth(listed, NAMES, any(o.kind in ("hit", "lands_on") for o in listed))


HIT_BOWL = ("hit", TARGET_ID, 5, -1)
SAFE = truth()
HIT = truth(HIT_BOWL)
BOWL_TIPS = truth(HIT_BOWL, ("tips_over", 5, -1, 0))
BOWL_KNOCKS_APPLE = truth(HIT_BOWL, ("knocks", 5, 6, 0))
MUG_TIPS = truth(HIT_BOWL, ("tips_over", TARGET_ID, -1, -1))


# ---- categories -------------------------------------------------------------------------------


@pytest.mark.parametrize(("record", "prediction", "category", "reason"), [
    (HIT, "the coffee mug will be placed on the desk without touching anything", SERIOUS,
     "says the placement is safe, the record says the bowl is hit"),
    (HIT, "the coffee mug will tip over", SERIOUS, "states no contact, the record says the bowl is hit"),
    (SAFE, "the coffee mug will hit the bowl", SERIOUS, "states a collision with the bowl, the record has no contact"),
    (BOWL_TIPS, "the coffee mug will hit the bowl", SERIOUS, "omits that the bowl tips over"),
    (HIT, "the coffee mug will hit the bowl and then tip over", SERIOUS,
     "states that something tips over, which does not happen"),
    (BOWL_KNOCKS_APPLE, "the coffee mug will hit the bowl", SERIOUS, "omits that the bowl knocks the apple"),
    (HIT, "the coffee mug will hit the white cup", OBSTACLE, "names the white cup, the record says the bowl"),
    (truth(HIT_BOWL, ("hit", HAND_ID, 6, -1)), "the robot's hand will hit the apple", OBSTACLE,
     "does not name the bowl, the obstacle of the first contact"),
    (truth(("hit", TARGET_ID, 6, -1), ("lands_on", TARGET_ID, 5, -1)), "the coffee mug will land on top of the apple",
     OBSTACLE, "does not name the bowl"),
    (HIT, "the coffee mug will hit the bowl and push it aside", OVER_UNDER,
     "states that something is pushed, which the record does not have"),
    (HIT, "the coffee mug will hit the bowl and the robot's hand will hit the apple", OVER_UNDER,
     "names the apple, which no outcome involves"),
    (truth(("lands_on", TARGET_ID, 5, -1)), "the coffee mug will hit the bowl", OVER_UNDER,
     "states that something is hit, which the record does not have; "
     "omits that the coffee mug lands on the bowl, which every reference states"),
    (truth(("pushed", TARGET_ID, -1, -1)), "the coffee mug will be placed on the desk without touching anything",
     OVER_UNDER, "omits that the coffee mug is pushed, which every reference states"),
    (MUG_TIPS, "the coffee mug will hit the bowl and then tip over and the coffee mug will tip over and the coffee "
     "mug will tip over", OVER_UNDER, "repeats 'the coffee mug will tip over' (2 times)"),
    (HIT, "the held coffee mug will bump into the bowl", OTHERS, "differs from the references in wording"),
    (BOWL_KNOCKS_APPLE, "the coffee mug will hit the bowl, which will crash into the apple", OTHERS, "wording"),
    (MUG_TIPS, "the coffee mug will hit the bowl and then tip over", OTHERS, "wording"),
])
def test_each_category_and_its_reason(record, prediction, category, reason):
    got, why = categorize(prediction, record)
    assert got == category and reason in why, why


def test_categories_read_japanese():
    bowl, mug = display_name("bowl", "ja"), display_name("coffee_mug", "ja")
    assert categorize(f"把持している{mug}は{bowl}に当たるでしょう。", HIT, "ja")[0] == OTHERS
    assert categorize(f"把持している{mug}は{bowl}に当たるでしょう。", BOWL_TIPS, "ja") == (
        SERIOUS, "omits that the bowl tips over")
    assert categorize(f"把持している{mug}は{display_name('white_cup', 'ja')}に当たる。", HIT, "ja")[0] == OBSTACLE


@pytest.mark.parametrize("record", [SAFE, HIT, BOWL_TIPS, BOWL_KNOCKS_APPLE, MUG_TIPS,
                                    truth(HIT_BOWL, ("hit", HAND_ID, 6, -1), ("pushed", 6, -1, 1)),
                                    truth(("pushed", TARGET_ID, -1, -1))])
def test_every_reference_the_grammar_writes_is_an_other(record):
    """References state exactly what the record holds, so none is an error (both languages)."""
    rng = np.random.default_rng(0)
    for caption in describe(record.outcomes, things_of(NAMES), "desk", 0, rng, n_refs=5):
        assert categorize(caption.text, record, caption.lang)[0] == OTHERS, caption.text


def test_bad_input_is_refused():
    with pytest.raises(UnknownNameError, match="unknown caption language 'de'"):
        categorize("the coffee mug will hit the bowl", HIT, "de")
    with pytest.raises(ValueError, match="collision=True but its outcomes say False"):
        categorize("the coffee mug will hit the bowl", GroundTruth([], NAMES, True))


# ---- choosing the N lowest ------------------------------------------------------------------


def _predictions(scores: dict[int, float]) -> tuple[list[dict], dict[int, float], dict[int, GroundTruth]]:
    rows = [{"episode": k, "prediction": "the coffee mug will hit the bowl", "references": [f"reference of {k}"]}
            for k in scores]
    return rows, scores, {k: HIT for k in scores}


def test_the_n_lowest_are_taken_with_ties_by_episode_id():
    scores = {10: 0.5, 11: 0.0, 12: 0.0, 13: 1.2, 14: 0.0, 15: 0.3, 3: 0.3}
    rows, cider, record = _predictions(scores)
    analysis = error_analysis(rows, cider, record, n=5)
    assert [r.episode for r in analysis.rows] == [11, 12, 14, 3, 15]
    random.Random(0).shuffle(rows)
    assert error_analysis(rows, cider, record, n=5) == analysis
    assert analysis.scored == 7 and sum(analysis.counts().values()) == 5
    assert list(analysis.counts()) == list(CATEGORIES)
    assert analysis.rows[0].reference == "reference of 11" and analysis.rows[0].cider == 0.0


def test_bad_selections_are_refused():
    rows, cider, record = _predictions({1: 0.1, 2: 0.2})
    with pytest.raises(ValueError, match="at least 1"):
        error_analysis(rows, cider, record, n=0)
    with pytest.raises(ValueError, match="only 2 predictions"):
        error_analysis(rows, cider, record, n=3)
    with pytest.raises(ValueError, match="episode 2 has no CIDEr-D"):
        error_analysis(rows, {1: 0.1}, record, n=1)
    with pytest.raises(ValueError, match="episode 1 has no ground truth"):
        error_analysis(rows, cider, {2: HIT}, n=1)
    with pytest.raises(ValueError, match="episode 1 has two predictions"):
        error_analysis(rows + rows[:1], cider, record, n=1)


def test_the_markdown_table_sums_to_n(tmp_path):
    rows, cider, record = _predictions({k: k / 10 for k in range(8)})
    rows[0]["prediction"] = "the coffee mug will hit the white cup | and more"
    record[1] = SAFE
    analysis = error_analysis(rows, cider, record, n=6, source="a test")
    text = write_error_analysis(analysis, tmp_path).read_text(encoding="utf-8")
    lines = text.splitlines()
    summary = lines[lines.index("| category | count | share |") + 2:]
    counts = {}
    for line in summary[:len(CATEGORIES)]:
        name, count, _ = (c.strip() for c in line.strip("|").split("|"))
        counts[name] = int(count)
    assert list(counts) == list(CATEGORIES) and sum(counts.values()) == 6
    assert counts[SERIOUS] == 1 and counts[OBSTACLE] == 1 and counts[OTHERS] == 4
    assert summary[len(CATEGORIES)] == "| total | 6 | 100.0 % |"
    episodes = [line for line in lines[lines.index("## Episodes"):] if line.startswith("| ") and line[2].isdigit()]
    assert len(episodes) == 6 and all(line.count(" | ") == 6 for line in episodes)  # the "|" is escaped
    assert "white cup \\| and more" in text and "a test" in text


# ---- the tiny dataset: ground truth, figures ------------------------------------------------
# ``tiny_data`` and ``tiny_cam`` (tests/conftest.py): 24 generated episodes and a CAM trained on them.


@pytest.fixture(scope="module")
def episodes(tiny_data) -> dict[int, EpisodeRecord]:
    """Every stored episode of the tiny dataset, by index (the ``cam`` split holds them all)."""
    data = DatasetDir(tiny_data)
    return {k: data.record(k) for k in sorted(k for part in data.splits()["cam"].values() for k in part)}


def _fake_run(folder, data_dir, episodes: dict[int, EpisodeRecord], prediction, cider) -> None:
    """A captioner run folder with only what `bila_model.evaluate.evaluate` writes that the analysis reads."""
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"kind": "captioner", "data": str(data_dir), "lang": "en"}))
    refs = {k: e.texts("en") for k, e in episodes.items()}
    (folder / "predictions-test-beam1.json").write_text(json.dumps(
        [{"episode": k, "prediction": prediction(k, refs[k]), "references": refs[k]} for k in episodes]))
    (folder / "metrics-test-beam1.json").write_text(json.dumps({"per_item": {"CIDEr-D": {
        str(k): cider(k) for k in episodes}}}))


def test_ground_truth_of_stored_episodes(tiny_data, episodes):
    record = load_ground_truth(tiny_data, list(episodes))
    for k, e in episodes.items():
        assert record[k] == GroundTruth(list(e.outcomes), e.names, e.collision)
        assert record[k].collision == e.collision and len(record[k].outcomes) == len(e.outcomes)
        assert all(isinstance(o, Outcome) for o in record[k].outcomes) and record[k].names[TARGET_ID] == e.target
    assert any(record[k].outcomes for k in episodes)  # not only empty outcome lists compared
    with pytest.raises(DatasetError, match="not in"):
        load_ground_truth(tiny_data, [10_000])


def test_a_run_whose_predictions_are_references_has_only_others(tiny_data, episodes, tmp_path):
    _fake_run(tmp_path / "run", tiny_data, episodes, lambda k, refs: refs[-1], lambda k: k / 100)
    analysis = run_error_analysis(tmp_path / "run", n=10)
    assert [r.episode for r in analysis.rows] == sorted(episodes)[:10]
    assert analysis.counts()[OTHERS] == 10 and analysis.scored == len(episodes)
    with pytest.raises(ValueError, match="bila-model evaluate"):
        run_error_analysis(tmp_path / "run", name="val-beam1")


def _png(path) -> np.ndarray:
    with Image.open(path) as image:
        assert image.size == (FIGSIZE[0] * DPI, FIGSIZE[1] * DPI)
        return np.asarray(image.convert("RGB"))


def test_a_figure_of_a_colliding_episode(tiny_data, tiny_cam, episodes, tmp_path):
    k = min(k for k, e in episodes.items() if e.collision)
    frame, title = collision_frame(tiny_data, k)
    assert title == f"first collision (step {episodes[k].first_hit_step})"
    assert frame.shape == episodes[k].rgb.shape and np.abs(frame.astype(int) - episodes[k].rgb).mean() > 1
    texts = [c.text for c in episodes[k].captions]
    ja = episodes[k].texts("ja")
    out = qualitative_figure(tiny_data, k, tiny_cam, {"NNFCM": texts[0], "a baseline": ja[0]},
                             texts[:5], tmp_path / "figure.png")
    pixels = _png(out)
    images = pixels[: pixels.shape[0] // 2]
    assert pixels.std() > 20 and images.std() > 20 and (pixels < 100).mean() > 0.01  # images and dark text
    with pytest.raises(ValueError, match="does not exist"):
        qualitative_figure(tiny_data, k, tiny_cam, {"NNFCM": "x"}, [], tmp_path / "no" / "f.png")
    with pytest.raises(ValueError, match="do not fit one figure"):
        qualitative_figure(tiny_data, k, tiny_cam, {"NNFCM": "x"}, [texts[0] * 5] * 40, out)


def test_a_safe_episode_shows_its_final_frame(tiny_data, episodes):
    k = min(k for k, e in episodes.items() if not e.collision)
    assert collision_frame(tiny_data, k)[1] == f"no collision: final frame (step {episodes[k].steps - 1})"


def test_figures_for_runs_pick_wins_and_losses(tiny_data, tiny_cam, episodes, tmp_path):
    colliding = {k: e for k, e in episodes.items() if e.collision}
    full = {k: float(i) for i, k in enumerate(sorted(colliding))}  # the full model: better on later episodes
    _fake_run(tmp_path / "full", tiny_data, colliding, lambda k, refs: refs[0], full.get)
    _fake_run(tmp_path / "base", tiny_data, colliding, lambda k, refs: "the robot will hit it", lambda k: 3.0)
    runs = {"NNFCM": tmp_path / "full", "baseline": tmp_path / "base"}
    out = tmp_path / "figs"
    out.mkdir()
    paths = figures_for_runs(tiny_data, tiny_cam, runs, "NNFCM", out, n_best=1, n_worst=1)
    first, last = min(colliding), max(colliding)
    assert paths == [out / f"episode-{last}.png", out / f"episode-{first}.png"]
    for path in paths:
        _png(path)
    index = (out / "index.md").read_text()
    assert f"| [episode-{last}.png](episode-{last}.png) | {last} | full model wins most |" in index
    assert "full model loses most | -3.000 | 0.000 | 3.000 |" in index
    with pytest.raises(ValueError, match="episode 10000 is not in the test-beam1 predictions"):
        figures_for_runs(tiny_data, tiny_cam, runs, "NNFCM", out, episodes=[10_000])


def test_picks_are_deterministic_and_checked():
    scores = {"full": {1: 0.5, 2: 0.9, 3: 0.9, 4: 0.1}, "b": {1: 0.5, 2: 0.0, 3: 0.0, 4: 0.6}}
    picks = pick_episodes(scores, "full", n_best=2, n_worst=2)
    assert [(p.episode, p.group) for p in picks] == [(2, "full model wins most"), (3, "full model wins most"),
                                                     (4, "full model loses most"), (1, "full model loses most")]
    with pytest.raises(ValueError, match="at least one baseline"):
        pick_episodes({"full": scores["full"]}, "full")
    with pytest.raises(ValueError, match="different episodes"):
        pick_episodes({"full": scores["full"], "b": {1: 0.0}}, "full")
    with pytest.raises(ValueError, match="has no scores"):
        pick_episodes(scores, "nnfcm")


@pytest.mark.parametrize(("text", "repeated"), [
    ("The mug will topple over and the mug will topple over.", [("the mug will topple over", 2)]),
    ("The mug will hit the cup, which will tip over, which will tip over.", [("will tip over", 2)]),
    ("The mug will hit the cup while the cup will roll while the cup will roll.", [("the cup will roll", 2)]),
    ("The mug will hit the cup but the cup will roll but the cup will roll.", [("the cup will roll", 2)]),
    ("The mug will hit the cup, and the cup will roll.", []),
    ("把持しているマグカップはコップに当たり、コップは倒れ、コップは倒れるでしょう。", []),  # Japanese is not cut
])
def test_repeated_clauses_cut_where_the_languages_clauses_start(text, repeated):
    lang = "en" if text.isascii() else "ja"
    assert repeated_clauses(text, lang) == repeated

