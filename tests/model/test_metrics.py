"""Caption metrics: the wrapper gives pycocoevalcap's own numbers; grounded scores read the grammar and resist
gaming (the cheap tricks each lose something).

The English tests need Java (the PTB tokenizer and METEOR); they share one
scorer, so METEOR's JVM (about 11 s to start) starts once for the module.
Japanese and grounded tests need no Java.
"""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from pycocoevalcap.bleu.bleu import Bleu
from pycocoevalcap.cider.cider import Cider
from pycocoevalcap.rouge.rouge import Rouge
from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer
from situations import things_of

from bila_model import metrics
from bila_model.metrics import CaptionScorer, GroundTruth, grounded_scores
from bila_sim.errors import BilaError, MissingDependencyError, UnknownNameError
from bila_sim.facts import Outcome, is_collision
from bila_sim.language.grammar import describe
from bila_sim.language.parse import predicted_kinds, primary_object

needs_java = pytest.mark.skipif(shutil.which("java") is None,
                                reason="the PTB tokenizer and METEOR need Java (`java` is not on PATH)")

PREDICTIONS = {
    "0": "The grasped plastic bottle will hit the white cup, which will fall over.",
    "1": "The held apple will knock the book off the desk.",
    "2": "The robot will place the banana on the shelf without touching anything.",
    "3": "The gripper will bump into the mug and push it aside.",
    "4": "The bottle will land on top of the book.",
    "5": "The teddy bear will strike the tennis ball, which will roll away.",
    "6": "The robot's arm will collide with the vase, and the vase will tip over.",
    "7": "The cup in the robot's hand will run into the apple.",
    "8": "When the robot places the box on the table, it will hit the can.",
    "9": "The held orange will brush against the white cup.",
}
REFERENCES = {
    "0": ["The plastic bottle in the robot's hand will hit the white cup and knock it over.",
          "The grasped plastic bottle will bump into the white cup, which will topple.",
          "The white cup will be hit by the held plastic bottle and fall over."],
    "1": ["The apple the robot is holding will knock the book off the desk.",
          "The grasped apple will hit the book, which will fall off the desk."],
    "2": ["The banana will be placed on the shelf without touching anything.",
          "The robot will set the banana on the shelf without colliding with anything.",
          "The held banana will reach the shelf without touching any of the obstacles."],
    "3": ["The robot's fingers will push the mug aside.",
          "The gripper will hit the mug, which will slide.",
          "The mug will be bumped by the gripper and shift out of place."],
    "4": ["The grasped bottle will end up on top of the book.",
          "The bottle in the robot's hand will come to rest on the book."],
    "5": ["The teddy bear will hit the tennis ball and send it rolling.",
          "The held teddy bear will strike the tennis ball, which will roll across the desk.",
          "The tennis ball will be struck by the teddy bear and roll away."],
    "6": ["The robot's arm will knock over the vase.",
          "The forearm will hit the vase, causing it to topple over."],
    "7": ["The held cup will run into the apple.", "The cup will collide with the apple.",
          "The grasped cup will bump into the apple."],
    "8": ["As the robot sets the box down, it will hit the can.",
          "The box being placed will strike the can."],
    "9": ["The held orange will brush against the white cup.",
          "The orange in the robot's hand will knock against the white cup.",
          "The white cup will be bumped by the grasped orange."],
}


@pytest.fixture(scope="module")
def scorer():
    with CaptionScorer() as s:
        yield s


def direct_english(predictions: dict[str, str], references: dict[str, list[str]]):
    """pycocoevalcap called the usual COCO way: references and predictions tokenised separately."""
    tokenizer = PTBTokenizer()
    gts = tokenizer.tokenize({k: [{"caption": r} for r in refs] for k, refs in references.items()})
    res = tokenizer.tokenize({k: [{"caption": predictions[k]}] for k in references})
    return gts, res


# ---- n-gram scores --------------------------------------------------------------------------


@needs_java
def test_english_scores_are_pycocoevalcaps(scorer):
    result = scorer.score(PREDICTIONS, REFERENCES)
    gts, res = direct_english(PREDICTIONS, REFERENCES)
    bleu, bleu_items = Bleu(4).compute_score(gts, res, verbose=0)
    rouge, rouge_items = Rouge().compute_score(gts, res)
    cider, cider_items = Cider().compute_score(gts, res)
    meteor, meteor_items = scorer.meteor.compute_score(gts, res)  # the same JVM, called directly
    assert result.corpus == {"BLEU-4": 100 * bleu[3], "METEOR": 100 * meteor,
                             "ROUGE-L": 100 * rouge, "CIDEr-D": 100 * cider}
    items = {"BLEU-4": bleu_items[3], "METEOR": meteor_items, "ROUGE-L": rouge_items, "CIDEr-D": cider_items}
    assert result.per_item == {m: dict(zip(REFERENCES, scores, strict=True)) for m, scores in items.items()}
    assert 0 < result.corpus["BLEU-4"] < 100 and result.per_item["CIDEr-D"]["9"] > 0


@needs_java
def test_meteor_jvm_is_started_once_and_reused(scorer):
    scorer.score(PREDICTIONS, REFERENCES)
    process = scorer.meteor.meteor_p
    again = scorer.score({"7": PREDICTIONS["7"], "9": PREDICTIONS["9"]}, {k: REFERENCES[k] for k in ("7", "9")})
    assert scorer.meteor.meteor_p is process and process.poll() is None
    assert set(again.per_item["METEOR"]) == {"7", "9"}


@needs_java
def test_an_item_scored_alone_gets_cider_zero(scorer):
    """CIDEr-D's IDF comes from the scored set: alone, every n-gram has IDF log(1/1) = 0."""
    alone = scorer.score({"9": PREDICTIONS["9"]}, {"9": REFERENCES["9"]})
    in_split = scorer.score(PREDICTIONS, REFERENCES)
    assert alone.corpus["CIDEr-D"] == 0.0 and alone.per_item["CIDEr-D"]["9"] == 0.0
    assert in_split.per_item["CIDEr-D"]["9"] > 1.0
    assert alone.per_item["BLEU-4"]["9"] == pytest.approx(in_split.per_item["BLEU-4"]["9"])


JA_PREDICTIONS = {"a": "把持しているペットボトルが白いコップに当たり、白いコップが倒れるでしょう。",
                  "b": "ロボットが持っているりんごが本を机から落とす！",
                  "c": "バナナは何にも触れずに棚の上に置かれる。"}
JA_REFERENCES = {"a": ["ペットボトルが白いコップを倒すでしょう。",
                       "白いコップにペットボトルがぶつかって、白いコップが倒れる。"],
                 "b": ["りんごが本を机から落とすだろう。", "りんごが本に当たり、本が机から落ちる。"],
                 "c": ["バナナはどの物にもぶつからずに棚に置かれる。",
                       "ロボットはバナナを何にも当てずに棚に置きます。"]}


def test_japanese_tokens_keep_compounds_and_drop_punctuation():
    pytest.importorskip("sudachipy")
    tokens = metrics.spaced_tokens("把持しているペットボトルが、白いコップに当たる。! ?", "ja").split(" ")
    assert "ペットボトル" in tokens and "コップ" in tokens
    assert not {"、", "。", "!", "?", ""} & set(tokens)


def test_japanese_scores_without_meteor():
    pytest.importorskip("sudachipy")
    with CaptionScorer() as s:
        result = s.score(JA_PREDICTIONS, JA_REFERENCES, lang="ja")
        assert s.meteor is None  # no JVM for Japanese
    gts = {k: [metrics.spaced_tokens(r, "ja") for r in refs] for k, refs in JA_REFERENCES.items()}
    res = {k: [metrics.spaced_tokens(JA_PREDICTIONS[k], "ja")] for k in JA_REFERENCES}
    assert result.corpus == {"BLEU-4": 100 * Bleu(4).compute_score(gts, res, verbose=0)[0][3], "METEOR": None,
                             "ROUGE-L": 100 * Rouge().compute_score(gts, res)[0],
                             "CIDEr-D": 100 * Cider().compute_score(gts, res)[0]}
    assert set(result.per_item) == {"BLEU-4", "ROUGE-L", "CIDEr-D"}
    assert result.corpus["CIDEr-D"] > 0


@pytest.mark.parametrize(("predictions", "references", "message"), [
    ({"a": "x", "b": "y"}, {"a": ["x"]}, "prediction 'b' has no references"),
    ({"a": "x"}, {"a": ["x"], "b": ["y"]}, "references 'b' has no prediction"),
    ({"a": "x", "b": "  "}, {"a": ["x"], "b": ["y"]}, "prediction 'b' is empty"),
    ({"a": "x", "b": "y"}, {"a": ["x"], "b": []}, "item 'b' has no reference"),
    ({"a": "x"}, {"a": "x"}, "references of 'a' must be a list"),
    ({"a": "x"}, {"a": ["x", ""]}, "item 'a' has an empty reference"),
])
def test_bad_inputs_name_the_first_bad_key(predictions, references, message):
    with pytest.raises(ValueError, match=message):
        CaptionScorer().score(predictions, references)


def test_unknown_language_is_refused():
    with pytest.raises(UnknownNameError, match="unknown caption language 'fr'"):
        CaptionScorer().score({"a": "x"}, {"a": ["x"]}, lang="fr")


def test_unwritable_tokenizer_folder_is_explained(monkeypatch):
    monkeypatch.setattr(metrics.os, "access", lambda path, mode: False)
    with pytest.raises(MissingDependencyError, match="virtual environment") as error:
        CaptionScorer().score({"a": "x"}, {"a": ["x"]})
    assert isinstance(error.value, BilaError) and isinstance(error.value, ImportError)


def test_missing_java_is_explained(monkeypatch):
    monkeypatch.setattr(metrics.shutil, "which", lambda name: None)
    with pytest.raises(MissingDependencyError, match="`java` is not on PATH"):
        CaptionScorer().score({"a": "x"}, {"a": ["x"]})


# ---- grounded scores ------------------------------------------------------------------------

NAMES = {1: "desk", 2: "hand", 3: "forearm", 4: "plastic_bottle", 5: "apple", 6: "white_cup", 7: "book",
         8: "tennis_ball"}
EPISODES = {
    "hit_tips_over": [Outcome("hit", 4, 6, 10, -1), Outcome("tips_over", 6, -1, 14, 0)],
    "chain": [Outcome("hit", 4, 5, 10, -1), Outcome("knocks", 5, 6, 20, 0), Outcome("rolls", 5, -1, 12, 0),
              Outcome("falls_off", 6, 1, 25, 1)],
    "lands_on": [Outcome("hit", 4, 7, 10, -1), Outcome("lands_on", 4, 7, 10, 0), Outcome("pushed", 7, -1, 12, 1)],
    "forearm": [Outcome("hit", 3, 8, 12, -1), Outcome("rolls", 8, -1, 30, 0)],
    "hand_then_target": [Outcome("hit", 2, 7, 9, -1), Outcome("hit", 4, 5, 10, -1)],
    "safe": [],
    "safe_tips_over": [Outcome("tips_over", 4, -1, 30, -1)],
}
TRUTH = {key: GroundTruth(outcomes, NAMES, is_collision(outcomes)) for key, outcomes in EPISODES.items()}


def references(key: str, seed: int = 0) -> list:
    return describe(EPISODES[key], things_of(NAMES), "desk", 0, np.random.default_rng(seed), n_refs=5)


def test_primary_object_follows_the_grammar():
    assert primary_object(EPISODES["hit_tips_over"], NAMES) == "white_cup"
    assert primary_object(EPISODES["lands_on"], NAMES) == "book"
    assert primary_object(EPISODES["forearm"], NAMES) == "tennis_ball"
    assert primary_object(EPISODES["hand_then_target"], NAMES) == "apple"  # the target's hit comes first
    assert primary_object(EPISODES["safe_tips_over"], NAMES) is None


def test_predicted_kinds_are_exactly_what_each_reference_states():
    for key, outcomes in EPISODES.items():
        for seed in range(20):
            for caption in references(key, seed):
                stated = {"hit" if outcomes[i].kind == "knocks" else outcomes[i].kind for i in caption.stated}
                stated |= set() if is_collision(outcomes) else {"safe"}
                assert predicted_kinds(caption.text, caption.lang) == stated, caption


def test_phrases_are_not_read_twice():
    assert predicted_kinds("The white cup will topple over.", "en") == {"tips_over"}
    assert predicted_kinds("The bottle will topple the white cup.", "en") == {"hit", "tips_over"}
    assert predicted_kinds("ペットボトルは周りの物に当たることなく机に置かれるでしょう。", "ja") == {"safe"}


FULL = {"obstacle_p": 100.0, "obstacle_r": 100.0, "obstacle_f1": 100.0, "consequence_p": 100.0,
        "consequence_r": 100.0, "consequence_f1": 100.0, "collision": 100.0, "parsed": 100.0}


@pytest.mark.parametrize("lang", ["en", "ja"])
def test_true_captions_score_full_marks(lang):
    for k in range(5):
        predictions = {key: [c.text for c in references(key) if c.lang == lang][k] for key in EPISODES}
        result = grounded_scores(predictions, TRUTH, lang)
        assert {m: result.corpus[m] for m in FULL} == FULL
        assert result.corpus["order"] >= 75.0  # the grammar tells a chain depth first, not always by step
        assert set(result.per_item["obstacle_f1"]) == set(EPISODES)


def one(text: str, key: str, lang: str = "en") -> dict:
    return grounded_scores({key: text}, {key: TRUTH[key]}, lang).corpus


def test_naming_every_obstacle_costs_precision():
    listed = one("The grasped plastic bottle will hit the apple, the white cup, the book and the tennis ball.",
                 "hit_tips_over")
    assert (listed["obstacle_p"], listed["obstacle_r"]) == (25.0, 100.0)
    assert listed["parsed"] == 0.0  # not a sentence the grammar writes: read leniently


def test_a_constant_consequence_is_wrong_of_the_wrong_object():
    # The old set-of-kinds accuracy counted this as right: something tips over, and something does.
    constant = one("The grasped plastic bottle will hit the white cup and then tip over.", "hit_tips_over")
    assert constant["obstacle_f1"] == 100.0
    assert (constant["consequence_p"], constant["consequence_r"]) == (0.0, 0.0)
    right = one("The grasped plastic bottle will hit the white cup, which will then tip over.", "hit_tips_over")
    assert right["consequence_f1"] == 100.0 and right["parsed"] == 100.0


def test_saying_nothing_costs_recall_and_safe_episodes_count_false_alarms():
    silent = one("The grasped plastic bottle will be placed on the desk without touching anything.",
                 "hit_tips_over")
    assert (silent["obstacle_p"], silent["obstacle_r"], silent["collision"]) == (None, 0.0, 0.0)
    alarm = grounded_scores({"safe": references("hit_tips_over")[0].text}, {"safe": TRUTH["safe"]})
    assert alarm.corpus["obstacle_p"] == 0.0 and alarm.corpus["collision"] == 0.0
    assert alarm.per_item["obstacle_f1"] == {"safe": 0.0}


def test_order_is_what_happens_first_told_first():
    right = one("The robot's arm will hit the tennis ball, which will then roll away.", "forearm")
    assert right["order"] == 100.0
    reversed_ = one("The tennis ball will roll away after the robot's arm will hit it.", "forearm")
    assert reversed_["order"] == 0.0
    assert one("The robot's arm will hit the tennis ball.", "forearm")["order"] is None  # nothing to order


def test_wrong_object_and_missed_collision_score_zero():
    text = references("hit_tips_over")[0].text
    assert "white cup" in text
    wrong = one(re.sub(r"white (ceramic )?cup", "book", text), "hit_tips_over")
    assert (wrong["obstacle_p"], wrong["obstacle_r"], wrong["collision"]) == (0.0, 0.0, 100.0)
    swapped = {"hit_tips_over": references("forearm")[0].text, "safe": references("hit_tips_over")[0].text,
               "forearm": references("safe")[0].text}
    result = grounded_scores(swapped, {k: TRUTH[k] for k in swapped})
    assert result.per_item["collision"] == {"hit_tips_over": 1.0, "safe": 0.0, "forearm": 0.0}
    assert result.per_item["obstacle_f1"] == {"hit_tips_over": 0.0, "safe": 0.0, "forearm": 0.0}


def test_grounded_scores_check_their_inputs():
    with pytest.raises(ValueError, match="prediction 'x' has no episode"):
        grounded_scores({"x": "The cup will hit the apple."}, TRUTH)
    only_safe = grounded_scores({"safe": references("safe")[0].text}, {"safe": TRUTH["safe"]})
    assert only_safe.corpus["obstacle_p"] is None and only_safe.corpus["obstacle_f1"] == 100.0
    assert only_safe.corpus["order"] is None and only_safe.per_item["obstacle_f1"] == {"safe": 1.0}


# ---- last: stopping the JVM (a later English score would start a new one) -------------------


@needs_java
def test_close_stops_the_meteor_jvm(scorer):
    scorer.score(PREDICTIONS, REFERENCES)
    process = scorer.meteor.meteor_p
    scorer.close()
    assert process.poll() is not None and scorer.meteor is None
    assert process.stdin.closed and process.stdout.closed
    scorer.close()  # twice is harmless
