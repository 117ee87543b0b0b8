"""Facts from sentences: what a caption states, read back from its text alone, in any registered language.

The inverse of `bila_sim.language.grammar`: each language's parser
(``bila_sim.language.<code>.parse``, on the shared machinery of
`bila_sim.language.reading`) is built from that language's own lexicon, so it
reads the captions' language rather than a paraphrase of it. `caption_facts`
recovers a caption's exact fact tuple (the round trip the tests check on every
generated caption); the lenient readers below it (`mentioned_objects`,
`predicted_kinds`) are what the grounded metrics apply to model outputs
(``bila_model.metrics``): exact for a sentence the grammar could have written,
by the lexicon's phrases wherever they occur for any other.
"""

from __future__ import annotations

import re
from functools import cache, lru_cache

from bila_sim.facts import OUTCOME_KINDS, STATES, Outcome, primary_interaction
from bila_sim.language.fact_strings import split_fact
from bila_sim.language.reading import CaptionParseError
from bila_sim.language.registry import Language, get
from bila_sim.world.catalog import OBJECTS

_OBJECT_NAMES = {o.name for o in OBJECTS}


def caption_facts(text: str, lang: str) -> tuple[str, ...]:
    """The sorted facts a caption states (`bila_sim.language.grammar`'s format), from its text alone;
    raises `CaptionParseError` for a sentence the grammar could not have written."""
    return tuple(sorted(get(lang).read(text)))


# ---- lenient readers for model outputs ---------------------------------------------------------


def mentioned_objects(text: str, lang: str) -> set[str]:
    """Catalogue names of the objects a caption mentions, longest display name first, so that
    the words of one name are never counted again as part of another (each is blanked once found)."""
    language = get(lang)
    rest, found = language.fold(text), set()
    for name, pattern in _mention_patterns(language):
        rest, n = pattern.subn("#", rest)
        if n:
            found.add(name)
    return found


@cache
def _mention_patterns(language: Language) -> tuple[tuple[str, re.Pattern[str]], ...]:
    """Every catalogue object with the pattern of its display name (`Language.name_pattern`), longest first."""
    by_length = sorted((o.name for o in OBJECTS), key=lambda n: -len(language.display_name(n)))
    return tuple((n, re.compile(language.name_pattern(language.display_name(n)))) for n in by_length)


@cache
def _outcome_phrases(language: Language) -> tuple[tuple[re.Pattern[str], frozenset[str]], ...]:
    table: dict[str, tuple[int, set[str]]] = {}
    for phrases, kinds in language.phrase_groups():
        for regex, size in phrases:
            table[regex] = (size, table.get(regex, (size, set()))[1] | kinds)
    ranked = sorted(table.items(), key=lambda item: -item[1][0])
    return tuple((re.compile(regex), frozenset(kinds)) for regex, (_, kinds) in ranked)


def outcome_phrases(lang: str) -> tuple[tuple[re.Pattern[str], frozenset[str]], ...]:
    """Every outcome phrase of the lexicon as a lenient pattern with the kinds it states, most
    specific first: a reader blanks out a phrase it found, so that its words are not read again
    as part of a shorter one. What `predicted_kinds` reads a model's sentence with, and what the
    episode browser marks in a caption (on the language's folded text, `Language.fold`)."""
    return _outcome_phrases(get(lang))


@lru_cache(maxsize=4096)
def _exact_facts(text: str, language: Language) -> tuple[tuple[str, tuple[str, ...]], ...] | None:
    """(kind, arguments) of every fact of a sentence the grammar could have written, else None.
    Cached: a metric reads each sentence with several readers, and each would parse it again."""
    try:
        facts = sorted(language.read(text))
    except CaptionParseError:
        return None
    return tuple((kind, tuple(args)) for kind, args in map(split_fact, facts))


def parses(text: str, lang: str) -> bool:
    """Whether the grammar could have written ``text`` (then every reader below is exact)."""
    return _exact_facts(text, get(lang)) is not None


def involved_objects(text: str, lang: str) -> set[str]:
    """Catalogue names of the objects a sentence says something happens to or with (the subjects
    and objects of the outcomes it states), not those it only names to say where another is
    ("the apple behind the book") or that it stays untouched. Exact for a sentence the grammar
    could have written; for any other (a model's), every object it mentions
    (`mentioned_objects`) when it states any outcome, none when it states none."""
    facts = _exact_facts(text, get(lang))
    if facts is None:
        return mentioned_objects(text, lang) if predicted_kinds(text, lang) - {"safe"} else set()
    names = {a.partition("@")[0] for kind, args in facts if kind in OUTCOME_KINDS for a in args}
    return names & _OBJECT_NAMES


def stated_consequences(text: str, lang: str) -> set[tuple[str, str]]:
    """(catalogue name, kind) of every change of state a sentence states (``tips_over``,
    ``falls_off``, ``rolls``, ``pushed``). Exact for a sentence the grammar could have written;
    for any other, whose clauses cannot be trusted to say of what, every state kind it states
    is taken as said of every object it mentions: an unreadable claim costs precision."""
    facts = _exact_facts(text, get(lang))
    if facts is not None:
        return {(args[0].partition("@")[0], kind) for kind, args in facts if kind in STATES and args}
    kinds = predicted_kinds(text, lang) & set(STATES)
    return {(name, kind) for name in mentioned_objects(text, lang) for kind in kinds}


def kind_positions(text: str, lang: str) -> dict[str, int]:
    """Where in ``text`` each outcome kind is first stated (character offset of its phrase), read
    by the lexicon's phrases (most specific first, each found phrase blanked out); a fused phrase
    ("knock over") gives its kinds one position. The order the sentence tells events in, and the
    kinds `predicted_kinds` reads in a sentence the grammar could not have written."""
    language = get(lang)
    rest = language.fold(text)
    first: dict[str, int] = {}
    for pattern, kinds in _outcome_phrases(language):
        for m in pattern.finditer(rest):
            for kind in kinds:
                first[kind] = min(first.get(kind, m.start()), m.start())
        rest = pattern.sub(lambda m: "#" * len(m.group()), rest)  # same length: offsets stay put
    return first


def predicted_kinds(text: str, lang: str) -> set[str]:
    """The outcome kinds a sentence states: "hit" (any contact, knocks included), "lands_on",
    "tips_over", "falls_off", "rolls", "pushed", and "safe" for a no-contact sentence.

    Exact (from `caption_facts`) for a sentence the grammar could have written; any other
    (a model's) is read leniently, by the lexicon's phrases wherever they occur."""
    facts = _exact_facts(text, get(lang))
    if facts is not None:
        return {"hit" if kind == "knocks" else kind for kind, _ in facts if kind in (*OUTCOME_KINDS, "safe")}
    return set(kind_positions(text, lang))


def primary_object(outcomes: list[Outcome], names: dict[int, str]) -> str | None:
    """Catalogue name of the obstacle of the primary interaction, the one every caption names;
    ``None`` when nothing is touched."""
    i = primary_interaction(outcomes)
    return None if i is None else names[outcomes[i].object]
