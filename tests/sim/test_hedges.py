"""Hedges that mean something: captions written from a future's likelihood say each outcome with the
band of its probability (`bila_sim.language.bands`), both languages read every band back exactly,
the bands' limits hold at 0.3, 0.6 and 0.9, what is below 0.3 is left unsaid with what it caused,
the truth check rejects a wrong band, and the independent check (`bila_sim.data.independent_hedges`)
agrees on the futures of a real generated dataset."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from situations import random_episode, random_likelihood, things_of, with_evidence

from bila_sim.data.futures import futures
from bila_sim.data.independent import FALSE, TRUE, Report
from bila_sim.data.independent_hedges import HedgedEpisode, add_hedged
from bila_sim.data.shards import DatasetDir
from bila_sim.facts import TARGET_ID, Outcome
from bila_sim.language.bands import band_of, band_range, in_band
from bila_sim.language.en import lexicon as en_words
from bila_sim.language.fact_strings import band_fact, split_band_fact
from bila_sim.language.grammar import describe
from bila_sim.language.ja import lexicon as ja_words
from bila_sim.language.parse import caption_facts
from bila_sim.language.truth import false_facts

NAMES = {1: "desk", 2: "hand", 3: "forearm", 4: "plastic_bottle", 5: "white_cup", 6: "book"}
THINGS = things_of(NAMES)
TIPS = [Outcome("hit", TARGET_ID, 5, 10, -1, speed=0.2), Outcome("tips_over", 5, -1, 20, 0, 0, 0.5)]
"""The bottle hits the cup, which tips over (evidenced)."""
HIT, TIPPED = "hit(plastic_bottle,white_cup)", "tips_over(white_cup)"
BAND_OF = {0.3: "possible", 0.45: "possible", 0.6: "likely", 0.75: "likely", 0.9: "certain", 1.0: "certain"}
"""A probability in each band, and each band's lower limit."""


def likelihood(touched: float, tips: float, collision: float | None = None) -> dict[tuple[str, int, int], float]:
    return {("collision", -1, -1): max(touched, collision or 0.0), ("touched", 5, -1): touched,
            ("hit", TARGET_ID, 5): touched, ("tips_over", 5, -1): tips}


def hedged(outcomes, likelihood_, seeds: int = 12, things=THINGS, destination: str = "desk"):
    """The captions of ``seeds`` seeds, each checked: its text reads back to its facts and every fact
    holds of the episode and the likelihood."""
    out = []
    for seed in range(seeds):
        for c in describe(outcomes, things, destination, 0, np.random.default_rng(seed), likelihood=likelihood_):
            assert caption_facts(c.text, c.lang) == c.facts, c.text
            assert false_facts(c.facts, outcomes, things, destination, 0, likelihood_) == [], c.text
            out.append(c)
    return out


def bare(fact: str) -> str:
    """A fact with its instances' locators dropped ("white_cup@left_of:book" is "white_cup")."""
    return re.sub(r"@[^,;)]*", "", fact)


def said_band(c, fact: str) -> str | None:
    """The band a caption says ``fact`` (bare names) with: its band fact's, certain when it says the
    fact without one; None when it does not say it."""
    facts = {bare(f) for f in c.facts}
    if fact not in facts:
        return None
    return next((s[0] for f in facts if (s := split_band_fact(f)) and s[1] == fact), "certain")


# ---- the declared bands --------------------------------------------------------------------------


def test_band_limits_are_0_3_0_6_and_0_9():
    assert [band_of(p) for p in (1.0, 0.9, 0.8999, 0.6, 0.5999, 0.3, 0.2999, 0.0)] == [
        "certain", "certain", "likely", "likely", "possible", "possible", None, None]
    assert [band_of(k / 10) for k in (3, 6, 9)] == ["possible", "likely", "certain"]  # k/n, as rollouts give them
    assert band_range("likely") == (0.6, 0.9) and band_range("possible") == (0.3, 0.6)
    assert in_band(0.9, "certain") and not in_band(0.9, "likely")
    with pytest.raises(ValueError, match="unknown band 'sure'"):
        in_band(0.5, "sure")


def test_a_likelihood_without_p_collision_is_refused():
    with pytest.raises(ValueError, match="no p\\(collision\\).*likelihood=None"):
        describe(TIPS, THINGS, "desk", 0, np.random.default_rng(0), likelihood={("touched", 5, -1): 1.0})


# ---- every band said and read back ---------------------------------------------------------------


EN_WORDS = {band: r"\b(?:" + "|".join(re.escape(w.lower().strip(" ,")) for w in (
    *en_words.MODAL[band], *en_words.SENTENCE_HEDGE[band])) + r")\b" for band in ("likely", "possible")}
"""Each hedged band's words in English: its modals and sentence hedges."""
JA_WORDS = {band: "|".join(re.escape(re.sub(r"\{\w\}|、", "", w)) for w in (
    *ja_words.SHORT_ENDINGS[band], *ja_words.LONG_ENDINGS[band], *ja_words.CLOSURES[band],
    *ja_words.BAND_ADVERBS[band])) for band in ("likely", "possible")}
"""Each hedged band's words in Japanese: its endings, closing links and adverbs."""


@pytest.mark.parametrize("p", sorted(BAND_OF))
def test_every_band_is_said_and_read_back_in_both_languages(p: float):
    band = BAND_OF[p]
    captions = hedged(TIPS, likelihood(p, p))
    for c in captions:
        assert said_band(c, HIT) == band and said_band(c, TIPPED) in (band, None), c.text
        if band == "certain":
            assert not any(f.startswith("band(") for f in c.facts), c.text
        words = EN_WORDS if c.lang == "en" else JA_WORDS
        if band != "certain":
            assert re.search(words[band], c.text.lower()), c.text
        other = [b for b in ("likely", "possible") if b != band]
        assert not any(re.search(words[b], c.text.lower()) for b in other if c.lang == "en"), c.text
    for lang in ("en", "ja"):
        assert any(said_band(c, TIPPED) == band for c in captions if c.lang == lang), (lang, p)


def test_each_clause_says_its_own_band():
    captions = hedged(TIPS, likelihood(1.0, 0.45), seeds=30)
    for c in captions:
        assert said_band(c, HIT) == "certain" and said_band(c, TIPPED) in ("possible", None), c.text
    for lang in ("en", "ja"):
        assert any(said_band(c, TIPPED) == "possible" for c in captions if c.lang == lang), lang


def test_english_sentence_hedges_say_the_one_band_of_every_clause():
    captions = hedged(TIPS, likelihood(0.75, 0.75), seeds=40)
    hedges = [c for c in captions if c.lang == "en" and c.text.startswith(tuple(en_words.HEDGE))]
    assert hedges
    for c in hedges:
        body = c.text[len(next(h for h in en_words.HEDGE if c.text.startswith(h))):]
        assert not re.search(EN_WORDS["likely"] + r"|\bmight\b", body.lower()), c.text
        assert said_band(c, HIT) == "likely"


def test_japanese_runs_open_with_an_adverb_after_a_certain_run():
    captions = hedged(TIPS, likelihood(1.0, 0.75), seeds=40)
    adverbs = "|".join(ja_words.BAND_ADVERBS["likely"])
    for c in captions:
        if c.lang == "ja" and said_band(c, TIPPED) == "likely":
            first, _, rest = c.text.partition("、" if "、" in c.text else "。")
            assert re.search(adverbs, rest), c.text  # the hedge starts after the certain hit
            assert not re.search(adverbs, first), c.text


# ---- unsaid below 0.3 ----------------------------------------------------------------------------


def test_below_0_3_an_outcome_and_what_it_caused_are_unsaid():
    for c in hedged(TIPS, likelihood(0.29, 0.9)):
        assert not {HIT, TIPPED} & {bare(f) for f in c.facts} and c.stated == (), c.text
        assert {f.partition("(")[0] for f in c.facts} <= {"place", "colour", "material", "size"}, c.text
    two_hits = [Outcome("hit", TARGET_ID, 5, 10, -1), Outcome("hit", 2, 6, 12, -1)]
    hits = {("collision", -1, -1): 1.0, ("hit", TARGET_ID, 5): 0.2, ("hit", 2, 6): 1.0}
    captions = hedged(two_hits, hits)
    assert all(HIT not in c.facts and "hit(hand,book)" in {bare(f) for f in c.facts} for c in captions)


def test_a_safe_placement_is_said_with_the_band_of_touching_nothing():
    rolls = [Outcome("rolls", TARGET_ID, -1, 30, -1)]
    for collision, band in ((0.0, "certain"), (0.25, "likely"), (0.5, "possible")):
        captions = hedged(rolls, {("collision", -1, -1): collision, ("rolls", TARGET_ID, -1): 1.0})
        assert all(said_band(c, "safe(plastic_bottle)") == band for c in captions)
        assert all(said_band(c, "rolls(plastic_bottle)") == "certain" for c in captions)
    unsafe = hedged(rolls, {("collision", -1, -1): 0.8, ("rolls", TARGET_ID, -1): 1.0})
    assert all("safe(plastic_bottle)" not in c.facts and "rolls(plastic_bottle)" in c.facts for c in unsafe)


def test_a_consequence_the_stored_outcomes_lack_is_told_with_its_band():
    only_hit = TIPS[:1]
    missing = {**likelihood(1.0, 0.0), ("falls_off", 5, -1): 0.7}
    captions = hedged(only_hit, missing)
    assert all(said_band(c, "falls_off(white_cup)") == "likely" for c in captions)
    c = captions[0]  # true of the future, not of the one stored rollout
    assert false_facts(c.facts, only_hit, THINGS, "desk", 0) != []


# ---- the truth check -----------------------------------------------------------------------------


def test_the_truth_check_rejects_a_wrong_band():
    c = hedged(TIPS, likelihood(0.75, 0.75), seeds=1)[0]
    assert band_fact("likely", HIT) in c.facts
    assert false_facts(c.facts, TIPS, THINGS, "desk", 0, likelihood(0.95, 0.75)) == [band_fact("likely", HIT), HIT]
    assert band_fact("likely", HIT) in false_facts(c.facts, TIPS, THINGS, "desk", 0)  # no likelihood, no hedge
    certain = hedged(TIPS, likelihood(1.0, 1.0), seeds=1)[0]
    assert HIT in false_facts(certain.facts, TIPS, THINGS, "desk", 0, likelihood(0.5, 1.0))  # said as certain
    swapped = [band_fact("possible", HIT) if f == band_fact("likely", HIT) else f for f in c.facts]
    assert band_fact("possible", HIT) in false_facts(swapped, TIPS, THINGS, "desk", 0, likelihood(0.75, 0.75))


def test_random_episodes_with_random_likelihoods_read_back_and_are_true():
    rng = np.random.default_rng(29)
    bands: set[str] = set()
    for episode in range(150):
        outcomes, names = random_episode(rng)
        outcomes = with_evidence(outcomes) if episode % 2 else outcomes
        things = things_of(names, episode)
        likely = random_likelihood(outcomes, rng, sorted(i for i in names if i >= TARGET_ID))
        captions = describe(outcomes, things, names[1], 0, np.random.default_rng(episode), likelihood=likely)
        assert captions == describe(outcomes, things, names[1], 0, np.random.default_rng(episode), likelihood=likely)
        for c in captions:
            assert caption_facts(c.text, c.lang) == c.facts, c.text
            assert false_facts(c.facts, outcomes, things, names[1], 0, likely) == [], c.text
            bands |= {s[0] for f in c.facts if (s := split_band_fact(f))}
    assert bands == {"likely", "possible"}


# ---- the independent check on real futures -------------------------------------------------------


@pytest.fixture(scope="module")
def with_futures(tiny_data: Path, tmp_path_factory) -> DatasetDir:
    """A copy of the tiny dataset with the futures of its configuration's rollout counts."""
    root = tmp_path_factory.mktemp("hedged") / "data"
    shutil.copytree(tiny_data, root)
    futures(root, workers=1, progress=False)
    return DatasetDir(root)


def _hedged_episodes(data: DatasetDir):
    """(record, its stored hedged captions) of every episode with noisy rollouts."""
    for shard in data.manifest["shards"]:
        for k in range(shard["first_index"], shard["first_index"] + shard["attempts"]):
            try:
                record = data.record(k)
            except Exception as error:  # a rejected attempt has no record
                assert "rejected" in str(error)
                continue
            if record.futures is None or not record.futures.noisy:
                assert record.futures is None or not record.futures.captions
                continue
            yield record, record.futures.captions  # as `bila-sim futures` stored them


def test_the_independent_check_agrees_on_real_futures(with_futures: DatasetDir):
    report, n = Report(with_futures.path), 0
    for record, captions in _hedged_episodes(with_futures):
        likely = record.futures.probabilities
        for c in captions:
            assert caption_facts(c.text, c.lang) == c.facts, c.text
            assert false_facts(c.facts, list(record.outcomes), record.things, record.destination,
                               record.placement_surface, likely) == [], c.text
        add_hedged(report, HedgedEpisode(record), captions)
        n += 1
    assert n > 0 and report.captions == 10 * n
    assert not any(t.false for t in report.tallies.values()), [f for f in report.findings if f.verdict == "false"]
    assert sum(t.true for t in report.tallies.values()) > 0


def test_the_independent_check_rejects_a_wrong_band(with_futures: DatasetDir):
    record, captions = next(iter(_hedged_episodes(with_futures)))
    episode = HedgedEpisode(record)
    c = captions[0]
    verdicts = episode.check_hedged(c.facts)
    fact = next(f for f in c.facts if f.startswith(("hit(", "tips_over(", "safe(")) and verdicts[f].verdict == TRUE)
    for wrong in ("certain", "likely", "possible"):
        if wrong != said_band(c, fact):
            judged = episode.check_hedged([*c.facts, band_fact(wrong, fact)])[band_fact(wrong, fact)]
            assert judged.verdict == FALSE, (wrong, fact, judged)
    assert episode.banded("certain", "tips_over(no_such_thing)").verdict == FALSE
    place = f"place({record.names[TARGET_ID]},{record.destination})"
    assert episode.check_hedged([place]) == {place: episode.check(place)}
