"""Grounded language: spatial words from constructed `Thing`s, sequence and causal words from
constructed outcome lists, Japanese that reads as a person writes, and the exact round trip
`caption_facts(text) == facts` over a real generated dataset."""

from __future__ import annotations

import re

import numpy as np
import pytest
from situations import random_episode, things_of, with_evidence

from bila_sim.data.shards import DatasetDir, ShardReader
from bila_sim.facts import TARGET_ID, Outcome, Thing
from bila_sim.language import relations
from bila_sim.language.en import lexicon as en_words
from bila_sim.language.grammar import describe
from bila_sim.language.parse import caption_facts

INF = float("inf")
TARGET = Thing(TARGET_ID, "plastic_bottle", (-0.8, 0.0, 0.7), -1, INF, 0, (-0.8, 0.7, 0.0))


def thing(i: int, name: str, x: float, z: float, board: int = 0, edge: float = 0.2, pixels: int = 900) -> Thing:
    """An object at ``x`` right and ``z`` ahead of the camera, which on the board are its x and y."""
    return Thing(i, name, (x, 0.1, z), board, edge, pixels, (x, z, 0.0))


# ---- relations ----------------------------------------------------------------------------------


def test_relations_need_a_clear_margin_and_visibility():
    a, b = thing(5, "apple", 0.0, 0.9), thing(6, "book", 0.10, 0.9)
    assert relations.holds("left_of", a, b) and relations.holds("right_of", b, a)
    assert not relations.holds("left_of", a, thing(6, "book", 0.03, 0.9))  # 3 cm is not clear
    assert not relations.holds("left_of", a, thing(6, "book", 0.10, 0.9, pixels=10))  # hidden
    assert relations.holds("behind", thing(5, "apple", 0.0, 1.0), thing(6, "book", 0.02, 0.9))
    assert not relations.holds("behind", thing(5, "apple", 0.0, 1.0), thing(6, "book", 0.3, 0.9))  # not in line
    assert not relations.holds("behind", thing(5, "apple", 0.0, 1.0, board=1), thing(6, "book", 0.0, 0.9))


def test_locators_pick_out_exactly_one_instance():
    left, right = thing(5, "apple", -0.2, 0.8), thing(6, "apple", 0.1, 1.0)
    book = thing(7, "book", 0.1, 0.85)
    things = [TARGET, left, right, book]
    assert "left" in relations.locators(left, things, 1) and "right" in relations.locators(right, things, 1)
    assert "near" in relations.locators(left, things, 1) and "far" in relations.locators(right, things, 1)
    assert "behind:book" in relations.locators(right, things, 1)
    assert "behind:book" not in relations.locators(left, things, 1)
    side_by_side = [TARGET, thing(5, "apple", 0.0, 0.9), thing(6, "apple", 0.02, 0.92)]
    assert relations.locators(side_by_side[1], side_by_side, 1) == []  # nothing tells them apart
    assert relations.locators(book, things, 1) == []  # a unique type needs no locator


def test_edge_board_and_size():
    vase = thing(5, "vase", 0.0, 0.9, edge=0.01)
    cup = thing(6, "white_cup", 0.2, 0.9, board=1)
    things = [TARGET, vase, cup, thing(7, "teddy_bear", -0.2, 1.0)]
    assert "edge" in relations.modifiers(vase, things, 2) and "upper" in relations.modifiers(cup, things, 2)
    assert "lower" in relations.modifiers(vase, things, 2)
    assert relations.size_word(thing(8, "rubiks_cube", 0, 1), [*things, thing(8, "rubiks_cube", 0, 1)]) == "small"
    assert relations.size_word(things[3], things) is None  # a bear is not twice the bottle


def test_duplicates_are_named_by_a_locator_that_resolves():
    things = (TARGET, thing(5, "apple", -0.2, 0.9), thing(6, "apple", 0.1, 1.0))
    outcomes = [Outcome("hit", TARGET_ID, 6, 10, -1)]
    for seed in range(10):
        for c in describe(outcomes, things, "desk", 0, np.random.default_rng(seed)):
            assert any(f.startswith("hit(plastic_bottle,apple@") for f in c.facts), c
            assert not any(f in c.facts for f in ("ref(apple,left)", "ref(apple,near)")), c  # those are apple 5's
            if c.lang == "en":
                locator = "on|at|behind|further|farther|furthest|farthest|in|to|toward|nearer|nearest|closest"
                assert not re.search(rf"\bthe apple\b(?! ({locator}))", c.text), c.text


# ---- sequence and causal words ---------------------------------------------------------------------

SEQUENCE = (r"\bthen\b|after which|afterwards|after that|\blater\b|\bnext\b|whereupon|eventually|subsequently|"
            r"right after|soon after|shortly after|in time|"
            r"てから|その後|そのあと|続いて|それから|やがて|次に|ほどなく|その直後|間もなく|次いで|しばらくして")
CAUSAL = (r"\bso\b|causing|as a result|consequently|therefore|\bthus\b|\bhence\b|accordingly|because of this|"
          r"as a consequence|leading|forcing|prompting|which means|with the result|in turn|"
          r"ので|ため|その結果|それにより|ことで|せいで|ことにより|その拍子|その勢い|そのせいで|結果として|その反動|その衝撃|"
          r"その弾み|それが原因|結果的に")
CAUSE_CLAIMING = (r"knock\w* (over|off|down|\w+ over|\w+ off|\w+ down|\w+ to|\w+ aside|\w+ out|\w+ onto)|"
                  r"be (knocked|tipped|pushed|shoved|sent|toppled|overturned|upended|flipped|brought|swept|bumped off|"
                  r"rolled|set rolling|moved|jostled out|shunted|nudged along|nudged aside|displaced)|"
                  r"topple (the|that|a|one)|send|get (knocked|toppled|tipped|sent|pushed|rolled|nudged|shoved|shifted)|"
                  r"\bmake (the|that|a|one)\b|\bcause\b|push (the|that|a|one|over)\b|shove|"
                  r"\bmove (the|that|a|one)\b|roll (the|that|a|one)\b|"
                  r"を(倒|ひっくり返|転倒させ|なぎ倒|落と|突き落と|押し出|転が|押しのけ|ずら|押しや|押|動か|転ばせ|突き倒|はじき|"
                  r"払い落と|スライドさせ|移動させ)|"
                  r"倒され|押し出され|転がされ|押しのけられ|押され|押しやられ|ひっくり返され|はじき|ずらされ|動かされ|はじかれ")
"""Words that claim a cause without a causal conjunction: fused verbs and agentless passives."""


def _many(outcomes: list[Outcome], things: tuple[Thing, ...], n: int = 30) -> list:
    return [c for seed in range(n) for c in describe(outcomes, things, "desk", 0, np.random.default_rng(seed))]


def test_sequence_words_follow_the_steps():
    # The toy car is hit at step 273, the flashlight at 339: a "then" may only lead from the car to the flashlight.
    things = (TARGET, thing(5, "flashlight", -0.2, 0.9), thing(6, "wooden_toy_car", 0.2, 0.9))
    outcomes = [Outcome("hit", TARGET_ID, 6, 273, -1), Outcome("hit", TARGET_ID, 5, 339, -1)]
    for c in _many(outcomes, things):
        if c.lang == "en" and re.search(SEQUENCE, c.text):
            assert c.text.index("toy car") < c.text.index("flashlight"), c.text
    simultaneous = [Outcome("hit", TARGET_ID, 6, 273, -1), Outcome("hit", 2, 5, 273, -1)]
    for c in _many(simultaneous, things):
        assert not re.search(SEQUENCE, c.text), c.text


def test_causal_words_only_with_evidence():
    things = (TARGET, thing(5, "vase", 0.0, 0.9))
    unevidenced = [Outcome("hit", TARGET_ID, 5, 10, -1, speed=0.2), Outcome("tips_over", 5, -1, 20, 0)]
    for c in _many(unevidenced, things):
        assert not re.search(CAUSAL, c.text) and not re.search(CAUSE_CLAIMING, c.text), c.text
    evidenced = [Outcome("hit", TARGET_ID, 5, 10, -1, speed=0.2), Outcome("tips_over", 5, -1, 20, 0, 0, 0.5)]
    texts = [c.text for c in _many(evidenced, things)]
    assert any(re.search(CAUSAL, t) for t in texts) and any(re.search(CAUSE_CLAIMING, t) for t in texts)


def test_degree_words_follow_the_struck_objects_jolt_not_the_impulse():
    things = (TARGET, thing(5, "vase", 0.0, 0.9))
    for speed, said in ((0.8, "hard"), (0.01, "light")):
        outcomes = [Outcome("hit", TARGET_ID, 5, 10, -1, speed=speed), Outcome("tips_over", 5, -1, 20, 0, 0, 0.5)]
        facts = [c.facts for c in _many(outcomes, things, 10)]
        assert any(f"{said}(plastic_bottle,vase)" in f for f in facts)
        other = "light" if said == "hard" else "hard"
        assert not any(x.startswith(other + "(") for f in facts for x in f)
    # A long resting contact adds up impulse without a jolt: no degree word says it was hard.
    middling = [Outcome("hit", TARGET_ID, 5, 10, -1, speed=0.2), Outcome("tips_over", 5, -1, 20, 0, 0, 50.0)]
    assert not any(x.startswith(("hard(", "light(")) for c in _many(middling, things, 10) for x in c.facts)


# ---- Japanese that reads as written -------------------------------------------------------------------

BAD_JAPANESE = (
    re.compile("(?<!手)(に|と|を)(つかんでいる|把持している|持っている|運んでいる)"),  # object first: "clinging to"
    re.compile("落とされ"),  # an object that falls on its own is not 落とされる
    re.compile("と考えられます"),  # not of the robot's own action
)


def test_japanese_avoids_known_bad_patterns():

    rng = np.random.default_rng(7)
    for episode in range(150):
        outcomes, names = random_episode(rng)
        outcomes = with_evidence(outcomes) if episode % 2 else outcomes
        for c in describe(outcomes, things_of(names, episode), names[1], 0, np.random.default_rng(episode)):
            if c.lang == "ja":
                for pattern in BAD_JAPANESE:
                    assert not pattern.search(c.text), c.text


# ---- round trip on real data ------------------------------------------------------------------------------


def test_no_english_verb_phrase_has_two_meanings():
    """A phrase in two tables (it was "jostle {o}", a plain hit and a fused hit-and-push) makes a
    sentence the parser cannot read back: episode 2423 of the default preset drew it and failed
    validation."""
    meanings = {"hit": en_words.HIT, "hit hard": en_words.HIT_HARD, "hit lightly": en_words.HIT_LIGHT,
                "lands on": en_words.LAND, **{f"hit and {kind}": v for kind, v in en_words.FUSED.items()}}
    passive = {"passive hit": en_words.PASSIVE_HIT,
               **{f"passive hit and {kind}": v for kind, v in en_words.FUSED_PASSIVE.items()}}
    for tables in (meanings, passive):
        seen: dict[str, str] = {}
        for meaning, phrases in tables.items():
            for phrase in phrases:
                assert seen.setdefault(phrase, meaning) == meaning, f"{phrase!r}: {seen[phrase]} and {meaning}"


def test_every_generated_caption_parses_back_to_its_facts(tiny_data):
    data = DatasetDir(tiny_data)
    n = 0
    for shard in data.manifest["shards"]:
        with ShardReader(tiny_data / shard["file"]) as reader:
            for row in range(len(reader)):
                for c in reader.record(row).captions:
                    assert caption_facts(c.text, c.lang) == c.facts, c.text
                    n += 1
    assert n > 0


@pytest.mark.slow
def test_round_trip_over_many_situations():

    rng = np.random.default_rng(11)
    for episode in range(1500):
        outcomes, names = random_episode(rng)
        outcomes = with_evidence(outcomes, float(rng.choice([0.05, 0.4, 2.0]))) if episode % 2 else outcomes
        board = int(rng.integers(2)) if names[1] == "two_board_shelf" else 0
        for c in describe(outcomes, things_of(names, episode), names[1], board, np.random.default_rng(episode)):
            assert caption_facts(c.text, c.lang) == c.facts, c.text
