"""The caption grammar: truthful, varied, deterministic references from hand-made outcome lists.

No simulation here: every episode is an `Outcome` list and a `Thing` tuple built by
hand (or by a small generator that follows `derive_outcomes`' rules), so the tests
are fast and each one pins down the sentence structure it is about. Every caption
is also parsed back: `caption_facts` must return exactly its facts.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from situations import random_episode, things_of, with_evidence

from bila_sim.errors import UnknownNameError
from bila_sim.facts import TARGET_ID, Outcome, is_collision
from bila_sim.language.grammar import Caption, describe, display_name, required
from bila_sim.language.ja import lexicon as ja_words
from bila_sim.language.parse import caption_facts, mentioned_objects
from bila_sim.language.registry import get
from bila_sim.world import catalog

NAMES = {1: "desk", 2: "hand", 3: "forearm", 4: "plastic_bottle", 5: "apple", 6: "white_cup",
         7: "book", 8: "baby_bottle"}
DUPLICATES = {1: "kitchen_counter", 2: "hand", 3: "forearm", 4: "tv_remote", 5: "apple", 6: "apple",
              7: "white_cup", 8: "white_cup", 9: "white_cup"}

EPISODES: dict[str, tuple[list[Outcome], dict[int, str]]] = {
    "hit_tips_over": ([Outcome("hit", 4, 6, 10, -1), Outcome("tips_over", 6, -1, 14, 0)], NAMES),
    "hit_falls_off": ([Outcome("hit", 4, 5, 10, -1), Outcome("falls_off", 5, 1, 20, 0)], NAMES),
    "hit_rolls": ([Outcome("hit", 4, 5, 10, -1), Outcome("rolls", 5, -1, 12, 0)], NAMES),
    "hit_pushed": ([Outcome("hit", 4, 7, 10, -1), Outcome("pushed", 7, -1, 12, 0)], NAMES),
    "chain": ([Outcome("hit", 4, 5, 10, -1), Outcome("knocks", 5, 6, 20, 0),
               Outcome("rolls", 5, -1, 12, 0), Outcome("falls_off", 6, 1, 25, 1)], NAMES),
    "long_chain": ([Outcome("hit", 4, 5, 10, -1), Outcome("knocks", 5, 6, 20, 0),
                    Outcome("knocks", 6, 7, 30, 1), Outcome("pushed", 5, -1, 12, 0),
                    Outcome("tips_over", 6, -1, 22, 1), Outcome("falls_off", 7, 1, 35, 2)], NAMES),
    "hand_and_forearm": ([Outcome("hit", 2, 7, 10, -1), Outcome("hit", 3, 6, 12, -1),
                          Outcome("tips_over", 6, -1, 14, 1), Outcome("pushed", 7, -1, 11, 0)], NAMES),
    "forearm_only": ([Outcome("hit", 3, 8, 12, -1), Outcome("falls_off", 8, 1, 30, 0)], NAMES),
    "lands_on_tips": ([Outcome("hit", 4, 7, 10, -1), Outcome("lands_on", 4, 7, 10, 0),
                       Outcome("tips_over", 7, -1, 12, 1)], NAMES),
    "lands_on_without_hit": ([Outcome("lands_on", 4, 6, 0, -1)], NAMES),
    "target_tips_after_hit": ([Outcome("hit", 4, 5, 10, -1), Outcome("tips_over", 4, -1, 15, 0),
                               Outcome("rolls", 5, -1, 12, 0)], NAMES),
    "hand_hit_target_rolls": ([Outcome("hit", 2, 6, 10, -1), Outcome("rolls", 4, -1, 15, -1)], NAMES),
    "many_hits": ([Outcome("hit", 4, 5, 10, -1), Outcome("hit", 2, 5, 11, -1), Outcome("hit", 3, 7, 12, -1),
                   Outcome("rolls", 5, -1, 14, 0), Outcome("pushed", 7, -1, 13, 2)], NAMES),
    "safe": ([], NAMES),
    "safe_tips_over": ([Outcome("tips_over", 4, -1, 30, -1)], NAMES),
    "safe_rolls": ([Outcome("rolls", 4, -1, 30, -1)], NAMES),
    "safe_falls_off": ([Outcome("falls_off", 4, 1, 30, -1)], NAMES),
    "duplicates": ([Outcome("hit", 4, 5, 10, -1), Outcome("knocks", 5, 6, 14, 0),
                    Outcome("rolls", 5, -1, 12, 0), Outcome("tips_over", 6, -1, 16, 1)], DUPLICATES),
    "three_cups": ([Outcome("hit", 4, 7, 10, -1), Outcome("hit", 2, 8, 11, -1), Outcome("hit", 3, 9, 12, -1),
                    Outcome("tips_over", 7, -1, 14, 0), Outcome("falls_off", 8, 1, 20, 1),
                    Outcome("rolls", 9, -1, 20, 2)], DUPLICATES),
}


def captions_for(name: str, seed: int = 0, n_refs: int = 5) -> list[Caption]:
    outcomes, names = EPISODES[name]
    return describe(outcomes, things_of(names), names[1], 0, np.random.default_rng(seed), n_refs)


def involved(outcomes: list[Outcome], stated: tuple[int, ...]) -> set[int]:
    """Objects (target or obstacles) that are the subject or object of a stated outcome."""
    ids = {i for j in stated for i in (outcomes[j].subject, outcomes[j].object)}
    return {i for i in ids if i >= TARGET_ID}


def check_invariants(outcomes: list[Outcome], names: dict[int, str], seed: int, n_refs: int = 5) -> None:
    """Everything every caption of every episode must satisfy."""
    destination, things = names[1], things_of(names, seed)
    refs = describe(outcomes, things, destination, 0, np.random.default_rng(seed), n_refs)
    assert [c.lang for c in refs] == ["en"] * n_refs + ["ja"] * n_refs
    assert refs == describe(outcomes, things, destination, 0, np.random.default_rng(seed), n_refs)
    must = required(outcomes)
    for lang in ("en", "ja"):
        assert len({c.text for c in refs if c.lang == lang}) >= min(3, n_refs)
    for c in refs:
        assert caption_facts(c.text, c.lang) == c.facts, c.text
        assert list(c.stated) == sorted(set(c.stated)) and all(0 <= i < len(outcomes) for i in c.stated)
        assert must <= set(c.stated), (c, must)
        assert all(outcomes[i].cause in c.stated for i in c.stated if outcomes[i].cause >= 0)
        ids = involved(outcomes, c.stated)
        mentioned = {names[i] for i in ids | {TARGET_ID}} | _located_by(c.facts)
        assert mentioned_objects(c.text, c.lang) <= mentioned | _cleared(c.facts), c.text
        for i in ids:
            # A name with a colour of its own may have an attribute inside ("the white ceramic cup").
            pattern = get(c.lang).name_pattern(display_name(names[i], c.lang))
            assert re.search(pattern, get(c.lang).fold(c.text)), (c.text, names[i])
            if c.lang == "ja":
                assert ja_words.NAMES[names[i]] in c.text, (c.text, names[i])
        if c.lang == "en":
            assert c.text[0].isupper() and c.text.endswith(".") and c.text.count(".") == 1, c.text
            assert " will " in c.text, c.text
        else:
            assert c.text.endswith("。") and c.text.count("。") == 1 and c.text.isascii() is False, c.text
    if not is_collision(outcomes):
        for c in refs:
            safe = r"(?i)without|nothing|clear of|avoid|no collision|no contact|unhindered|ずに|ことなく|避けて"
            assert re.search(safe, c.text), c.text
            assert any(f.startswith("safe(") for f in c.facts), c


def _located_by(facts: tuple[str, ...]) -> set[str]:
    """Objects a caption names only to say where another one is ("the apple behind the book")."""
    return {name.rstrip(")") for f in facts
            if f.startswith(("behind(", "front(", "left_of(", "right_of(", "next_to(", "between("))
            for name in f.split(",")[1:]}


def _cleared(facts: tuple[str, ...]) -> set[str]:
    """Obstacles a safe caption says nothing touches."""
    return {f.split(",")[1].rstrip(")").split("@")[0] for f in facts if f.startswith("clear(")}


# ---- display names and grounding ------------------------------------------------------------


def test_display_names():
    assert display_name("plastic_bottle", "en") == "plastic bottle"
    assert display_name("rubiks_cube", "en") == "Rubik's cube"
    assert display_name("tv_remote", "en") == "TV remote"
    assert display_name("black_soy_sauce_bottle", "en") == "black soy sauce bottle"
    assert display_name("dining_table", "en") == "dining table"
    assert display_name("hand", "en") == "robot's hand" and display_name("forearm", "ja") == "ロボットの腕"
    assert display_name("rubiks_cube", "ja") == "ルービックキューブ"
    assert display_name("desk", "ja") == "机"
    assert display_name("japanese_room", "ja") == "和室"
    for entry in (*catalog.ROOMS, *catalog.OBJECTS, *catalog.DESTINATIONS):
        assert display_name(entry.name, "ja") == ja_words.NAMES[entry.name]
        assert "_" not in display_name(entry.name, "en")


def test_display_name_rejects_unknown_names_and_languages():
    with pytest.raises(UnknownNameError, match="spoon"):
        display_name("spoon", "en")
    with pytest.raises(UnknownNameError, match="unknown caption language 'fr'; valid caption language names are: en"):
        display_name("apple", "fr")


def test_mentioned_objects_takes_the_longest_name_first():
    text = "The baby bottle will hit the white cup, and the pencil cup will fall off the desk."
    assert mentioned_objects(text, "en") == {"baby_bottle", "white_cup", "pencil_cup"}
    assert mentioned_objects("One of the apples will knock over the other apple.", "en") == {"apple"}
    assert mentioned_objects("The desk lamp will fall off the desk.", "en") == {"desk_lamp"}
    assert mentioned_objects("The robot's hand will hit the toy robot.", "en") == {"toy_robot"}
    assert mentioned_objects("The grasped Rubik's cube will topple two tissue boxes.", "en") == \
        {"rubiks_cube", "tissue_box"}
    assert mentioned_objects("The held pineapple will land on the desk.", "en") == set()
    ja = "哺乳瓶が白いコップに当たり、ケチャップの容器が机から落ちるでしょう。"
    assert mentioned_objects(ja, "ja") == {"baby_bottle", "white_cup", "ketchup_container"}
    ja = "木のおもちゃの車がアヒルのおもちゃにぶつかる。"
    assert mentioned_objects(ja, "ja") == {"wooden_toy_car", "rubber_duck"}


# ---- hand-made episodes -----------------------------------------------------------------------


@pytest.mark.parametrize("episode", sorted(EPISODES))
def test_invariants_of_hand_made_episodes(episode: str):
    outcomes, names = EPISODES[episode]
    for seed in range(8):
        check_invariants(outcomes, names, seed)


@pytest.mark.parametrize("episode", sorted(EPISODES))
def test_seeds_change_the_wording(episode: str):
    texts = {tuple(c.text for c in captions_for(episode, seed)) for seed in range(4)}
    assert len(texts) > 1


def test_primary_interaction_and_major_consequences_are_required():
    outcomes, _ = EPISODES["long_chain"]
    assert required(outcomes) == {0, 1}  # the apple knocks the cup (its first major); the rest is optional
    outcomes, _ = EPISODES["lands_on_tips"]
    assert {1, 2} <= required(outcomes)
    outcomes, _ = EPISODES["many_hits"]
    assert required(outcomes) == {0, 3}
    outcomes, _ = EPISODES["forearm_only"]
    assert required(outcomes) == {0, 1}
    assert required(EPISODES["safe_tips_over"][0]) == {0}
    assert required([]) == set()


def test_minor_outcomes_are_sometimes_stated_and_sometimes_not():
    stated = [c.stated for seed in range(30) for c in captions_for("many_hits", seed)]
    for minor in (1, 2, 4):
        assert any(minor in s for s in stated) and any(minor not in s for s in stated)


def test_chain_names_every_link():
    assert required(EPISODES["chain"][0]) == {0, 2}  # the apple rolls (step 12) before it knocks the cup
    full = [c for seed in range(20) for c in captions_for("chain", seed) if c.stated == (0, 1, 2, 3)]
    assert full  # the rest of the chain is told now and then, always from its start
    for c in full:
        if c.lang == "en":
            assert {"plastic bottle", "apple", "white cup"} <= set(_words_of(c.text))
        else:
            assert all(w in c.text for w in ("ペットボトル", "りんご", "白いコップ"))


def _words_of(text: str) -> list[str]:
    lowered = text.lower()
    return [w for w in ("plastic bottle", "apple", "white cup", "desk") if w in lowered]


def test_lands_on_is_said_as_landing():
    for c in captions_for("lands_on_tips"):
        if c.lang == "en":
            assert re.search(r"on top of|come to rest on|resting on|sitting on|land on|come down on|stacked on|"
                             r"touch down on|perch|atop|settle|rest on|sit on|balanced|alight|stop on|wind up|"
                             r"finish up|drop onto|lie on top|stacked", c.text), c.text
        else:
            assert re.search("の上|覆いかぶさ|のしかか|乗り上げ", c.text), c.text


def test_hand_and_forearm_are_named_as_the_robot():
    texts = [c.text for seed in range(5) for episode in ("hand_and_forearm", "forearm_only")
             for c in captions_for(episode, seed)]
    en = " ".join(t for t in texts if t.isascii())
    assert re.search(r"hand|gripper|fingers", en) and re.search(r"arm|forearm", en)
    ja = "".join(t for t in texts if not t.isascii())
    assert re.search("手|グリッパー|指", ja) and re.search("腕|アーム", ja)


def test_consequences_are_said_of_their_own_object():
    # The apple rolls; the white cup, touched by the forearm, does nothing.
    outcomes = [Outcome("hit", 4, 5, 10, -1), Outcome("hit", 3, 6, 11, -1), Outcome("rolls", 5, -1, 14, 0)]
    for seed in range(20):
        for c in describe(outcomes, things_of(NAMES), "desk", 0, np.random.default_rng(seed)):
            separator = ", " if c.lang == "en" else "、"
            cup, apple = display_name("white_cup", c.lang), display_name("apple", c.lang)
            for part in c.text.split(separator):
                if cup in part and apple not in part:
                    assert not re.search("roll|転が", part), c.text


def test_safe_placement_with_the_target_tipping_over():
    for c in captions_for("safe_tips_over"):
        assert c.stated == (0,)
        assert re.search(r"fall|tip|toppl|keel|on its side|knocked|go down|tumble|flip|overturn|go over|capsize|flop|"
                         r"pitch over|balance|come down|crash over|clatter over|upend|brought down|tilt|slump|collapse|"
                         r"倒|転倒|ひっくり返|横転|転ぶ|転げる", c.text), c.text
    for c in captions_for("safe"):
        assert c.stated == ()
        assert not re.search(r"fall|tip|topple|roll|倒|落|転が", c.text), c.text
        assert "safe(plastic_bottle)" in c.facts


def test_duplicated_types_never_get_a_bare_definite_article():
    for seed in range(10):
        for c in captions_for("duplicates", seed) + captions_for("three_cups", seed):
            if c.lang == "en":
                assert not re.search(r"\bthe (apple|white cup)\b(?! (on|in|at|to|next|beside|behind|just|close|near"
                                     r"|further|farther|furthest|farthest|closer|closest|nearest|nearer|over|toward|adjacent|neighbouring|by|alongside"
                                     r"|directly|right|left|along))", c.text, re.IGNORECASE), c.text


def test_fewer_references_and_none():
    refs = captions_for("chain", n_refs=2)
    assert len(refs) == 4 and len({c.text for c in refs[:2]}) == 2
    assert captions_for("chain", n_refs=0) == []


# ---- property test over generated episodes ----------------------------------------------------


def test_invariants_of_random_episodes():
    rng = np.random.default_rng(2024)
    kinds: set[str] = set()
    for episode in range(300):
        outcomes, names = random_episode(rng)
        kinds |= {o.kind for o in outcomes}
        if rng.random() < 0.5:
            outcomes = with_evidence(outcomes, float(rng.choice([0.05, 0.5, 2.0])))
        check_invariants(outcomes, names, seed=episode, n_refs=int(rng.integers(1, 7)))
    assert kinds == {"hit", "lands_on", "knocks", "tips_over", "falls_off", "rolls", "pushed"}
