"""The language seam: a third caption language is one folder and one `register` call.

A toy "pig latin" language is written into a temporary folder, imported as a
package and registered; the language-neutral planner must then describe every
episode in it too, and the neutral readers must read its sentences back
through it, with no word of English or Japanese in between. Were the planner to
fall back on English words for any language but Japanese, or a reader to branch
on the code, the toy's sentences would not read back into their facts.
"""

from __future__ import annotations

import importlib
import sys
import textwrap

import numpy as np
import pytest
from situations import random_episode, things_of, with_evidence

from bila_sim.errors import UnknownNameError
from bila_sim.language import (
    Language,
    caption_facts,
    codes,
    describe,
    display_name,
    get,
    kind_positions,
    mentioned_objects,
    predicted_kinds,
    register,
    required,
    template_caption,
    tokenize,
    unregister,
)

TOY_LEXICON = '''
"""Pig latin: each word of a catalogue name moved round its first vowel ("bottle" -> "ottlebay")."""

from bila_sim.world.catalog import DESTINATIONS, OBJECTS, ROOMS


def pig(words: str) -> str:
    out = []
    for word in words.split("_"):
        k = next((k for k, ch in enumerate(word) if ch in "aeiou"), 0)
        out.append(word + "way" if k == 0 else word[k:] + word[:k] + "ay")
    return "-".join(out)


NAMES = {e.name: pig(e.name) for e in (*OBJECTS, *DESTINATIONS, *ROOMS)} | {"hand": "andhay", "forearm": "orearmfay"}
COLOUR = {o.colour: pig(o.colour) for o in OBJECTS if o.colour}
MATERIAL = {o.material: pig(o.material) for o in OBJECTS if o.material}
SIZE = {"small": ("allsmay", "ittlelay"), "big": ("igbay",)}
AGENT = {"hand": ("[andhay]",), "forearm": ("[orearmfay]",)}
TARGET = ("[{x}]",)
TARGET_AGAIN = ("[{x}]",)
BOARD = {"upper": ("upperway",), "lower": ("owerlay",)}
PLACE_BOARD = ("{d} {b}",)
ATTRIBUTE_SEPARATOR = " "
SECOND_ATTRIBUTE_P = 0.5
VERBS = {"hit": "itshay", "knocks": "ockskay", "lands_on": "andslay-onway", "tips_over": "ipstay-overway",
         "falls_off": "allsfay-offway", "rolls": "ollsray", "pushed": "ushedpay"}
SAFE = "afesay-onway"
HEDGES = ("", "erhapspay ", "aybemay ", "urelysay ", "ikelylay ")
"""Free words before a sentence, so that an episode has more than one way to be told."""
TEMPLATE = "[{target}] itshay [{obstacle}] ; [{target}] {consequence} ."
OBSTACLE_TEMPLATE = "[{target}] itshay [{obstacle}] ; [{obstacle}] {consequence} ."
CONSEQUENCES = {k: VERBS[k] for k in ("tips_over", "falls_off", "rolls", "pushed")}
'''

TOY_LANGUAGE = '''
"""Sentences of bracketed noun phrases and one verb a clause: "[T] itshay [O] ; [O] ipstay-overway ."."""

import re

from bila_sim.facts import STATES, TARGET_ID
from bila_sim.language.fact_strings import locator_fact
from bila_sim.language.grammar import Refs, Sentence
from bila_sim.language.parse import CaptionParseError
from bila_sim.language.registry import Language, Templates
from bila_sim.world.catalog import OBJECTS
from toy_pig_latin import lexicon

_NP = re.compile(r"\\[([^\\]]+)\\]")
_CLAUSE = re.compile(r"(\\[[^\\]]+\\]) (\\S+)(?: (.+))?")
_NAMES = {said: name for name, said in lexicon.NAMES.items()}
_KINDS = {said: kind for kind, said in lexicon.VERBS.items()}
_BOARDS = {said: code for code, words in lexicon.BOARD.items() for said in words}
_ATTRIBUTES = ({w: ("colour", k) for k, w in lexicon.COLOUR.items()}
               | {w: ("material", k) for k, w in lexicon.MATERIAL.items()}
               | {w: ("size", k) for k, ws in lexicon.SIZE.items() for w in ws})


def obstacle(refs: Refs, i: int, x: str, first: str, again: bool) -> str:
    name, code = refs.things[i].name, refs.codes[i]
    if code is None:
        return f"[{first}]"
    refs.facts.add(locator_fact(name, code))
    return f"[{first}|{code}]"


def sentence(c: Sentence) -> str:
    hedge, clauses = c.pick(lexicon.HEDGES), []
    if not c.collision:
        clauses.append(f"{c.refs(TARGET_ID)} {lexicon.SAFE} {c.place()}")
        c.facts.add(f"safe({c.refs.canon(TARGET_ID)})")
    for k, (i, fused) in enumerate(c.clauses):
        o = c.outcomes[i]
        if o.kind in STATES:
            clauses.append(f"{c.refs(o.subject)} {lexicon.VERBS[o.kind]}")
        else:
            clauses.append(f"{c.refs(o.subject)} {lexicon.VERBS[o.kind]} {c.refs(o.object)}")
            if fused >= 0:  # one verb in English ("knocks it over"): here "so", osay, says the cause
                clauses[-1] += f" osay {c.refs(o.object)} {lexicon.VERBS[c.outcomes[fused].kind]}"
        c.state(k)
    return hedge + " ; ".join(clauses) + " ."


def read(text: str) -> set[str]:
    try:
        return _read(text)
    except (KeyError, AttributeError, TypeError) as e:
        raise CaptionParseError(f"not pig latin: {text!r}") from e


def _read(text: str) -> set[str]:
    facts: set[str] = set()

    def entity(phrase: str) -> str:
        words, _, code = _NP.fullmatch(phrase).group(1).partition("|")
        *attributes, said = words.split(" ")
        name = _NAMES[said]
        entity = f"{name}@{code}" if code else name
        if code:
            facts.add(locator_fact(name, code))
        for word in attributes:
            kind, value = _ATTRIBUTES[word]
            facts.add(f"{kind}({entity},{value})")
        return entity

    if not text.endswith(" ."):
        raise CaptionParseError(f"no full stop: {text!r}")
    body = text.removesuffix(" .")
    for hedge in filter(None, lexicon.HEDGES):
        body = body.removeprefix(hedge)
    for clause in body.split(" ; "):
        said = []
        for part in clause.split(" osay "):
            subject, verb, rest = _CLAUSE.fullmatch(part).groups()
            subject = entity(subject)
            if verb == lexicon.SAFE:
                dest, _, board = rest.partition(" ")
                where = _NAMES[dest] + (f":{_BOARDS[board]}" if board else "")
                facts |= {f"safe({subject})", f"place({subject},{where})"}
                continue
            said.append(f"{_KINDS[verb]}({subject})" if _KINDS[verb] in STATES
                        else f"{_KINDS[verb]}({subject},{entity(rest)})")
        facts |= set(said)
        if len(said) == 2:
            facts.add(f"so({said[0]};{said[1]})")
    return facts


def fold(text: str) -> str:
    return text


def phrase_groups():
    groups = [([(re.escape(said), len(said))], {"hit" if kind == "knocks" else kind})
              for kind, said in lexicon.VERBS.items()]
    return [*groups, ([(re.escape(lexicon.SAFE), len(lexicon.SAFE))], {"safe"})]


LANGUAGE = Language(
    code="pl", name="Pig Latin", lexicon=lexicon, display_name=lexicon.NAMES.__getitem__,
    obstacle=obstacle, sentence=sentence, read=read, fold=fold, clauses=lambda text: [],
    name_pattern=re.escape, phrase_groups=phrase_groups, tokens=str.split, separator=" ",
    templates=Templates(lexicon.TEMPLATE, lexicon.OBSTACLE_TEMPLATE, lexicon.CONSEQUENCES))
'''


@pytest.fixture
def pig_latin(tmp_path, monkeypatch):
    """The toy language, imported from a temporary folder and registered for one test only."""
    package = tmp_path / "toy_pig_latin"
    package.mkdir()
    (package / "lexicon.py").write_text(textwrap.dedent(TOY_LEXICON))
    (package / "__init__.py").write_text(textwrap.dedent(TOY_LANGUAGE))
    monkeypatch.syspath_prepend(str(tmp_path))
    before = codes()
    language = importlib.import_module("toy_pig_latin").LANGUAGE
    register(language)
    try:
        yield language
    finally:
        unregister(language.code)
        for name in ("toy_pig_latin", "toy_pig_latin.lexicon"):
            sys.modules.pop(name, None)
    assert codes() == before


def test_the_registry_lists_english_and_japanese_and_names_them_when_asked_for_another():
    assert codes() == ("en", "ja")
    assert isinstance(get("ja"), Language) and get("en").name == "English"
    with pytest.raises(UnknownNameError, match="caption language 'pl'; valid caption language names are: en, ja"):
        get("pl")
    with pytest.raises(ValueError, match="registered already"):
        register(get("en"))


def test_a_registered_language_is_described_and_read_back_into_the_same_facts(pig_latin):
    assert codes() == ("en", "ja", "pl") and get("pl") is pig_latin
    rng = np.random.default_rng(7)
    kinds: set[str] = set()
    for seed in range(150):
        outcomes, names = random_episode(rng)
        if seed % 2:
            outcomes = with_evidence(outcomes)
        things = things_of(names, seed)
        captions = describe(outcomes, things, names[1], 0, np.random.default_rng(seed), n_refs=3)
        assert [c.lang for c in captions] == ["en"] * 3 + ["ja"] * 3 + ["pl"] * 3
        for c in captions[6:]:
            assert c.text.endswith(" .") and c.text.count("[") >= 1, c.text
            assert caption_facts(c.text, "pl") == c.facts, c.text
            assert required(outcomes) <= set(c.stated), c
            kinds |= {f.partition("(")[0] for f in c.facts}
        # a language registered last draws after the others: theirs are what they were without it
        unregister("pl")
        try:
            plain = describe(outcomes, things, names[1], 0, np.random.default_rng(seed), n_refs=3)
        finally:
            register(pig_latin)
        assert captions[:6] == plain
    assert {"hit", "knocks", "lands_on", "tips_over", "safe", "place", "ref", "colour", "material"} <= kinds


def test_the_neutral_readers_and_templates_reach_a_registered_language(pig_latin):
    assert display_name("plastic_bottle", "pl") == "asticplay-ottlebay"
    text = template_caption("pl", "plastic_bottle", "white_cup", "rolls")
    assert text == "[asticplay-ottlebay] itshay [itewhay-upcay] ; [asticplay-ottlebay] ollsray ."
    assert caption_facts(text, "pl") == ("hit(plastic_bottle,white_cup)", "rolls(plastic_bottle)")
    assert predicted_kinds(text, "pl") == {"hit", "rolls"}
    assert mentioned_objects(text, "pl") == {"plastic_bottle", "white_cup"}
    assert tokenize(text, "pl")[:2] == ["[asticplay-ottlebay]", "itshay"]
    loose = "erhapspay [itewhay-upcay] ollsray"  # not a sentence the toy writes: read by its phrases
    assert predicted_kinds(loose, "pl") == {"rolls"} and kind_positions(loose, "pl") == {"rolls": 26}
