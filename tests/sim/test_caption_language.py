"""Caption language: order facts (then / so) and the between locator read back exactly, "after a
while" only after a long gap, English adjective order, safe sentences without repetition, Japanese
subjects, no hedge in a caption of the stored outcomes, and the frame counter
(`tools/caption_frames.py`) on a real dataset."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
from situations import random_episode, things_of, with_evidence

from bila_sim.facts import TARGET_ID, Outcome, Thing
from bila_sim.language.fact_strings import split_fact, split_order_fact
from bila_sim.language.grammar import LONG_GAP, describe
from bila_sim.language.ja import lexicon as ja_words
from bila_sim.language.ja import parse as ja_parse
from bila_sim.language.parse import caption_facts
from bila_sim.language.reading import TOKEN, Reader
from bila_sim.world.physics import TIMESTEP

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import caption_frames  # noqa: E402

INF = float("inf")
TARGET = Thing(TARGET_ID, "plastic_bottle", (-0.8, 0.0, 0.7), -1, INF, 0, (-0.8, 0.7, 0.0))


def thing(i: int, name: str, x: float, z: float) -> Thing:
    return Thing(i, name, (x, 0.1, z), 0, 0.2, 900, (x, z, 0.0))


def _many(outcomes, things, n=40, destination="desk"):
    return [c for seed in range(n) for c in describe(outcomes, things, destination, 0, np.random.default_rng(seed))]


def _round_trip(captions):
    for c in captions:
        assert caption_facts(c.text, c.lang) == c.facts, c.text


# ---- order facts ------------------------------------------------------------------------------------


def test_order_facts_round_trip():
    things = (TARGET, thing(5, "vase", 0.0, 0.9), thing(6, "book", 0.2, 0.9))
    outcomes = [Outcome("hit", TARGET_ID, 5, 10, -1), Outcome("knocks", 5, 6, 40, 0, 0, 0.5),
                Outcome("tips_over", 6, -1, 80, 1, 0, 0.5)]
    captions = _many(outcomes, things)
    _round_trip(captions)
    for lang in ("en", "ja"):
        facts = {f for c in captions if c.lang == lang for f in c.facts}
        assert any(f.startswith("then(") for f in facts), lang
        assert any(f.startswith("so(") for f in facts), lang


def test_fused_verb_states_its_cause():
    things = (TARGET, thing(5, "vase", 0.0, 0.9))
    outcomes = [Outcome("hit", TARGET_ID, 5, 10, -1), Outcome("tips_over", 5, -1, 20, 0, 0, 0.5)]
    captions = _many(outcomes, things)
    _round_trip(captions)
    assert any("so(hit(plastic_bottle,vase);tips_over(vase))" in c.facts for c in captions)


def _outcome_steps(fact: str, outcomes: list[Outcome], names: dict[int, str]) -> list[Outcome]:
    kind, args = split_fact(fact)
    bare = [a.split("@")[0] for a in args]
    return [o for o in outcomes if o.kind == kind and names.get(o.subject) == bare[0]
            and (len(bare) == 1 or names.get(o.object) == bare[1] or kind == "falls_off")]


def test_no_then_or_so_against_the_steps():
    rng = np.random.default_rng(5)
    for episode in range(120):
        outcomes, names = random_episode(rng)
        if episode % 2:
            outcomes = with_evidence(outcomes)
        for c in describe(outcomes, things_of(names, episode), names[1], 0, np.random.default_rng(episode)):
            assert caption_facts(c.text, c.lang) == c.facts, c.text
            for fact in c.facts:
                order = split_order_fact(fact)
                if order is None:
                    continue
                word, p, q = order
                ps, qs = _outcome_steps(p, outcomes, names), _outcome_steps(q, outcomes, names)
                assert ps and qs, (fact, c.text)
                if word == "then":
                    assert any(a.step < b.step for a in ps for b in qs), (fact, c.text)
                else:
                    assert any(b.cause == outcomes.index(a) and b.evidenced for a in ps for b in qs), (fact, c.text)


AFTER_A_WHILE = r"after a while|some time later|a little while later|after a short while|しばらく"


def test_after_a_while_only_after_a_long_gap():
    things = (TARGET, thing(5, "vase", -0.2, 0.9), thing(6, "book", 0.2, 0.9))
    long_steps = int(LONG_GAP / TIMESTEP) + 10
    short = [Outcome("hit", TARGET_ID, 5, 10, -1), Outcome("hit", TARGET_ID, 6, 20, -1)]
    long = [Outcome("hit", TARGET_ID, 5, 10, -1), Outcome("hit", TARGET_ID, 6, 10 + long_steps, -1)]
    # The second hit is a minor outcome, said by a few references in a hundred.
    short_captions, long_captions = _many(short, things, 80), _many(long, things, 300)
    _round_trip(short_captions + long_captions)
    assert not any(re.search(AFTER_A_WHILE, c.text) for c in short_captions)
    for lang in ("en", "ja"):
        assert any(re.search(AFTER_A_WHILE, c.text) for c in long_captions if c.lang == lang), lang


# ---- the between locator --------------------------------------------------------------------------


def test_between_locator_round_trip():
    # Two apples: the one between the book and the vase is told apart by them.
    things = (TARGET, thing(5, "book", -0.12, 0.9), thing(6, "apple", 0.0, 0.9), thing(7, "vase", 0.12, 0.9),
              thing(8, "apple", 0.3, 1.1))
    outcomes = [Outcome("hit", TARGET_ID, 6, 10, -1)]
    captions = _many(outcomes, things, 80)
    _round_trip(captions)
    for lang, word in (("en", "between the book and the vase"), ("ja", "本と花瓶")):
        said = [c for c in captions if c.lang == lang and "between(apple,book,vase)" in c.facts]
        assert said, lang
        assert all(word in c.text for c in said), [c.text for c in said]
        assert all("hit(plastic_bottle,apple@between:book+vase)" in c.facts for c in said)


# ---- English ---------------------------------------------------------------------------------------


def test_english_adjective_order():
    things = (Thing(TARGET_ID, "blue_cigarette_box", (-0.8, 0.0, 0.7), -1, INF, 0, (-0.8, 0.7, 0.0)),
              thing(5, "black_soy_sauce_bottle", 0.0, 0.9), thing(6, "white_cup", 0.2, 0.9))
    outcomes = [Outcome("hit", TARGET_ID, 5, 10, -1), Outcome("hit", TARGET_ID, 6, 12, -1)]
    captions = _many(outcomes, things)
    _round_trip(captions)
    texts = [c.text.lower() for c in captions if c.lang == "en"]
    assert not any(re.search(r"(glass|cardboard|ceramic) (black|blue|white) ", t) for t in texts), texts
    assert any("black glass soy sauce bottle" in t for t in texts)
    assert any("blue cardboard cigarette box" in t for t in texts)


def test_safe_sentences_do_not_repeat_themselves():
    names = {1: "desk", 2: "hand", 3: "forearm", 4: "plastic_bottle", 5: "apple", 6: "white_cup", 7: "book"}
    for outcomes in ([], [Outcome("tips_over", 4, -1, 30, -1)]):
        captions = _many(outcomes, things_of(names), 60)
        _round_trip(captions)
        for c in captions:
            if c.lang == "en":
                assert c.text.count("without") <= 1, c.text
                assert c.text.count("touching") <= 1, c.text


# ---- Japanese --------------------------------------------------------------------------------------


def _segments(text: str) -> list[str]:
    r = Reader(ja_parse._language())
    body = ja_parse._np_regex().sub(lambda m: ja_parse._noun_phrase(m, r), text.rstrip("。"))
    return [s for s in body.split("、") if s not in ja_words.CONNECTIVES]


def _japanese_captions(seed: int, episodes: int):
    """The Japanese references of ``episodes`` random episodes."""
    rng = np.random.default_rng(seed)
    for episode in range(episodes):
        outcomes, names = random_episode(rng)
        for c in describe(outcomes, things_of(names, episode), names[1], 0, np.random.default_rng(episode)):
            if c.lang == "ja":
                yield c


def test_japanese_subject_is_said_after_an_opening_and_where_it_changes():
    seen = 0
    for c in _japanese_captions(3, 150):
        assert "指先" not in c.text or "ロボットの指先" in c.text, c.text
        assert not re.search("わずかに(倒|押し倒|なぎ倒|ひっくり返)", c.text), c.text
        assert not re.search("(接触|衝突)を起こ|強打|収ま", c.text), c.text
        body = c.text
        for hedge in sorted(ja_words.HEDGE, key=len, reverse=True):
            if body.startswith(hedge):
                body = body[len(hedge):]
                break
        segments = [s for s in _segments(body) if s + "、" not in ja_words.OPENERS]
        if len(segments) > 1 and any(re.fullmatch(ja_parse._frame(t), segments[0])
                                     for ts in ja_words.WHEN.values() for t in ts):
            assert re.match(rf"{TOKEN}が", segments[1]), c.text
            seen += 1
    assert seen > 10


def test_captions_of_the_stored_outcomes_carry_no_hedge():
    """Without a likelihood a hedge would say nothing: no sentence hedge, no modal but "will", no
    Japanese band adverb, closing link or hedged ending."""
    hedged_endings = [e[3:] for table in (ja_words.SHORT_ENDINGS, ja_words.LONG_ENDINGS)
                      for band in ("likely", "possible") for e in table[band]]
    adverbs = [a for words in ja_words.BAND_ADVERBS.values() for a in words]
    rng = np.random.default_rng(9)
    for episode in range(150):
        outcomes, names = random_episode(rng)
        for c in describe(outcomes, things_of(names, episode), names[1], 0, np.random.default_rng(episode)):
            assert not any(f.startswith("band(") for f in c.facts), c.text
            if c.lang == "en":
                assert not re.search(r"\b(might|may|could|probably|likely|perhaps|maybe|possibly|chances)\b",
                                     c.text.lower()), c.text
            else:
                assert not any(c.text.rstrip("。").endswith(e) for e in hedged_endings), c.text
                assert not any(a in c.text for a in adverbs), c.text
                assert not any(w in c.text for w in ("可能性", "公算", "かもしれ", "おそれ")), c.text


# ---- the frame counter ---------------------------------------------------------------------------------


def test_frames_abstract_noun_and_verb_phrases():
    en = ("The grasped red apple will hit the blue glass vase on the left and then fall over.",
          "Probably the lifted orange will bump into the book and then topple.")
    assert {caption_frames.frame(t, "en") for t in en} == {"NP will VP and then VP"}
    ja = ("持ち上げたりんごは花瓶に当たり、その後、倒れるでしょう。",
          "たぶん、運んでいるオレンジは本にぶつかり、その後、転倒するでしょう。")
    assert {caption_frames.frame(t, "ja") for t in ja} == {"NPはVP、その後、VPでしょう"}


def test_frame_counter_on_a_generated_dataset(tiny_data, capsys):
    status = caption_frames.main([str(tiny_data), "--top", "5"])
    out = capsys.readouterr().out
    assert "== en:" in out and "== ja:" in out and "share" in out
    for lang in ("en", "ja"):
        texts = caption_frames.dataset_texts(tiny_data, lang)
        counts = caption_frames.count_frames(texts, lang)
        assert sum(counts.values()) == len(texts) > 0
        assert len(counts) >= caption_frames.MIN_FRAMES, caption_frames.table(counts, 10)
    assert status == (1 if "MISSED" in out else 0)
