"""Facts from sentences: which objects and outcome kinds a caption states.

The inverse of `bila_sim.language.grammar`, built from the grammar's own
phrase lists, so it reads the captions' language rather than a paraphrase of
it. The metrics that check a caption against what happened
(``bila_model.metrics.grounded_scores``) stand on these functions.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from functools import cache

from bila_sim.errors import ConfigError
from bila_sim.facts import STATES, Outcome, primary_interaction
from bila_sim.language import grammar
from bila_sim.language.grammar import LANGS, JaVerb, conjugate, display_name
from bila_sim.world.catalog import OBJECTS


def _pattern(name: str) -> re.Pattern[str]:
    """A display name as a whole word, plural allowed ("apple", "apples", not "pineapple")."""
    return re.compile(r"(?<![a-z'])" + re.escape(display_name(name, "en").lower()) + r"(?:e?s)?(?![a-z])")


_OBJECT_NAMES = sorted((o.name for o in OBJECTS), key=lambda n: -len(display_name(n, "en")))
_EN_PATTERNS = {n: _pattern(n) for n in _OBJECT_NAMES}
_JA_ORDER = sorted((o.name for o in OBJECTS), key=lambda n: -len(display_name(n, "ja")))


def mentioned_objects(text: str, lang: str) -> set[str]:
    """Catalogue names of the objects a caption mentions, longest display name first, so that
    the words of one name are never counted again as part of another."""
    rest = text.lower() if lang == "en" else text
    found = set()
    for name in _OBJECT_NAMES if lang == "en" else _JA_ORDER:
        if lang == "en":
            rest, n = _EN_PATTERNS[name].subn("#", rest)
        else:
            n = rest.count(display_name(name, "ja"))
            rest = rest.replace(display_name(name, "ja"), "#")
        if n:
            found.add(name)
    return found


_PLACEHOLDER = re.compile(r"\{(\w)\}")
_EN_NOUN_PHRASE = r"(?:the|an?|one|another|that|it)\b"
"""How every object or agent phrase of the grammar begins ("the apple", "one of the apples", "it")."""
_EN_PHRASE_REST = r"(?:(?!\b(?:and|will|which|while|so|but|because|since)\b)[^,.])*?"
"""The rest of a noun phrase: never past a clause boundary."""


def _template_regex(template: str, slot: Callable[[str, bool], str]) -> tuple[str, int]:
    """A grammar template as a regex and its specificity: literal characters, plus one per slot
    kept (so "topple {o}" ranks above "topple").

    A leading placeholder (the subject) is dropped, since it tells nothing; the
    others become ``slot(name, is_last)``, with an empty slot at the end dropped
    together with the space before it.
    """
    parts = _PLACEHOLDER.split(template)
    if len(parts) > 1 and not parts[0].strip():
        parts = parts[2:]
        parts[0] = parts[0].lstrip()
    if len(parts) > 1 and not parts[-1].strip() and not slot(parts[-2], True):
        parts = parts[:-2]
        parts[-1] = parts[-1].rstrip()
    regex = re.escape(parts[0])
    for k in range(1, len(parts), 2):
        regex += slot(parts[k], k == len(parts) - 2 and not parts[-1]) + re.escape(parts[k + 1])
    return regex, sum(len(p.strip()) for p in parts[0::2]) + len(parts) // 2


def _en_slot(name: str, last: bool) -> str:
    if name == "d":  # the destination, after a literal "the"
        return "" if last else r"[^,.]+?"
    return _EN_NOUN_PHRASE if last else _EN_NOUN_PHRASE + _EN_PHRASE_REST


def _ja_slot(name: str, last: bool) -> str:
    return r"[^、。]+?"


def _en_phrase(template: str) -> tuple[str, int]:
    """An English template as a whole-word regex."""
    regex, size = _template_regex(template.lower(), _en_slot)
    return r"(?<![a-z'])" + regex + r"(?![a-z])", size


def _ja_phrase(template: str | JaVerb) -> tuple[str, int]:
    """A Japanese opening, or a predicate (complement, verb, class) with its verb in any form
    the grammar conjugates it to (dictionary form, 連用形, て形). The subject may stand between
    an object complement and its verb (the object-first order: 白いコップにペットボトルが当たる)."""
    if isinstance(template, str):
        return _template_regex(template, _ja_slot)
    complement, verb, cls = template
    regex, size = _template_regex(complement, _ja_slot)
    regex += r"(?:[^、。]*?が)?" if complement.startswith("{o}") else ""
    forms = sorted({verb, *conjugate(verb, cls)}, key=len, reverse=True)
    return regex + "(?:" + "|".join(map(re.escape, forms)) + ")", size + len(forms[-1])


def _phrase_groups(lang: str) -> list[tuple[list[tuple[str, int]], set[str]]]:
    """(phrase regexes with their specificity, kinds each one states), from the grammar's own lists."""
    g = grammar
    if lang == "en":
        groups = [((*g.EN_SAFE, *g.EN_SAFE_ONLY), {"safe"}),
                  ((*g.EN_HIT, *g.EN_KNOCK, *g.EN_PASSIVE_HIT), {"hit"}), (g.EN_LAND, {"lands_on"})]
        for kind in STATES:
            groups += [((*g.EN_STATE[kind], *g.EN_STATE_CAUSED[kind]), {kind}),
                       ((*g.EN_FUSED[kind], *g.EN_FUSED_PASSIVE[kind]), {"hit", kind})]
        return [([_en_phrase(t) for t in templates], kinds) for templates, kinds in groups]
    groups = [(tuple(opening for opening, _, _ in g.JA_SAFE), {"safe"}),
              ((*g.JA_HIT, *g.JA_KNOCK), {"hit"}), (g.JA_LAND, {"lands_on"})]
    for kind in STATES:
        groups += [((*g.JA_STATE[kind], *g.JA_STATE_CAUSED[kind]), {kind}), (g.JA_FUSED[kind], {"hit", kind})]
    return [([_ja_phrase(t) for t in templates], kinds) for templates, kinds in groups]


@cache
def _phrases(lang: str) -> tuple[tuple[re.Pattern[str], frozenset[str]], ...]:
    """Every phrase pattern with its kinds, most specific first: a phrase found is blanked out,
    so that its words are not read again as part of a shorter one ("topple over" is not
    "topple {o}", "周りの物に当たることなく" is not "{o}に当たる")."""
    table: dict[str, tuple[int, set[str]]] = {}
    for phrases, kinds in _phrase_groups(lang):
        for regex, size in phrases:
            table[regex] = (size, table.get(regex, (size, set()))[1] | kinds)
    ranked = sorted(table.items(), key=lambda item: -item[1][0])
    return tuple((re.compile(regex), frozenset(kinds)) for regex, (_, kinds) in ranked)


def predicted_kinds(text: str, lang: str) -> set[str]:
    """The outcome kinds a sentence states: "hit" (any contact, knocks included), "lands_on",
    "tips_over", "falls_off", "rolls", "pushed", and "safe" for a no-contact sentence."""
    if lang not in LANGS:
        raise ConfigError(f"unknown language {lang!r}; use one of {', '.join(LANGS)}")
    rest = text.lower() if lang == "en" else text
    found: set[str] = set()
    for pattern, kinds in _phrases(lang):
        rest, n = pattern.subn("#", rest)
        if n:
            found |= kinds
    return found


def primary_object(outcomes: list[Outcome], names: dict[int, str]) -> str | None:
    """Catalogue name of the obstacle of the primary interaction, the one every caption names:
    the first lands_on, else the target's first hit, else the hand's or forearm's first hit;
    ``None`` when nothing is touched."""
    i = primary_interaction(outcomes)
    return None if i is None else names[outcomes[i].object]
