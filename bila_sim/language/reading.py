"""What every language's parser shares: the reader's state, noun-phrase tokens, clause facts, places.

A language's parser (``bila_sim.language.<code>.parse``) replaces each noun
phrase of a sentence by a token that carries its canonical instance (`Reader`,
`noun_phrase`), cuts the rest into clauses and hands each clause's kinds,
subject and object to `Clauses.add`, which writes the facts in the grammar's
format. The tables these helpers compile come from the language's lexicon, so
they are cached per `Language`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache

from bila_sim.language.bands import CERTAIN, HEDGED
from bila_sim.language.fact_strings import band_fact, locator_fact
from bila_sim.language.registry import Language
from bila_sim.world.catalog import DESTINATIONS, OBJECTS

TOKEN = r"#\d+#"
"""A noun phrase once `Reader.token` has replaced it."""
TARGETS = {o.name for o in OBJECTS if o.role == "target"}
_PLACEHOLDER = re.compile(r"\{(\w)\}")


class CaptionParseError(ValueError):
    """A sentence the grammar could not have written."""


def alt(options: Iterable[str]) -> str:
    """A regex alternation of literal strings, longest first (so a longer name wins)."""
    return "(?:" + "|".join(re.escape(o) for o in sorted(set(options), key=len, reverse=True)) + ")"


@dataclass
class Reader:
    """What reading one sentence accumulates: tokens for noun phrases and the facts."""

    language: Language
    entities: list[str] = field(default_factory=list)
    last: dict[str, str] = field(default_factory=dict)
    facts: set[str] = field(default_factory=set)

    def token(self, entity: str) -> str:
        self.entities.append(entity)
        return f"#{len(self.entities) - 1}#"

    def entity(self, token: str) -> str:
        return self.entities[int(token.strip("#"))]


@cache
def names(language: Language) -> dict[str, str]:
    """Display name (folded, as the parser reads text) -> catalogue name, for every object."""
    return {language.fold(language.display_name(o.name)): o.name for o in OBJECTS}


@cache
def dests(language: Language) -> dict[str, str]:
    """Display name (folded) -> catalogue name, for every destination."""
    return {language.fold(language.display_name(d.name)): d.name for d in DESTINATIONS}


@cache
def locator_table(language: Language) -> list[tuple[re.Pattern[str], str]]:
    """(regex of one locator phrase, its code or ``rel:`` awaiting the object it names)."""
    names_, dests_ = alt(names(language)), alt(dests(language))
    out = []
    for code, phrases in language.lexicon.LOCATOR.items():
        for phrase in phrases:
            regex = re.escape(language.fold(phrase))
            regex = regex.replace(re.escape("{b}"), f"(?P<b>{names_})").replace(re.escape("{d}"), dests_)
            regex = regex.replace(re.escape("{c}"), f"(?P<c>{names_})")
            out.append((re.compile(regex), code))
    return out


def locator_code(text: str, language: Language) -> str:
    """The code of a locator phrase ("behind:book" for "behind the book", "between:book+vase" for
    "between the book and the vase")."""
    for regex, code in locator_table(language):
        m = regex.fullmatch(text)
        if m:
            if "c" in regex.groupindex:
                return f"{code}:{names(language)[m.group('b')]}+{names(language)[m.group('c')]}"
            return f"{code}:{names(language)[m.group('b')]}" if "b" in regex.groupindex else code
    raise CaptionParseError(f"not a locator: {text!r}")


def locator_pattern(language: Language) -> str:
    """Every locator phrase in one alternation (unnamed groups), longest first."""
    patterns = sorted((r.pattern for r, _ in locator_table(language)), key=len, reverse=True)
    return "|".join(patterns).replace("?P<b>", "").replace("?P<c>", "")


@cache
def attribute_words(language: Language) -> dict[str, tuple[str, str]]:
    """Attribute word -> (fact kind, value)."""
    lexicon = language.lexicon
    out = {w: ("colour", k) for k, w in lexicon.COLOUR.items()}
    out |= {w: ("material", k) for k, w in lexicon.MATERIAL.items()}
    for k, ws in lexicon.SIZE.items():
        out |= {w: ("size", k) for w in ws}
    return out


def _split_attrs(text: str, language: Language) -> list[tuple[str, str]]:
    table = attribute_words(language)
    out = []
    rest = text.strip()
    while rest:
        for w in sorted(table, key=len, reverse=True):
            if rest.startswith(w):
                out.append(table[w])
                rest = rest[len(w):].strip()
                break
        else:
            raise CaptionParseError(f"not attributes: {text!r}")
    return out


def agent_token(text: str, r: Reader) -> str:
    """The token for a matched phrase naming the robot's hand or arm."""
    forms = r.language.lexicon.AGENT
    agent = next(k for k, v in forms.items() if text in {r.language.fold(f) for f in v})
    return r.token(agent)


def noun_phrase(r: Reader, name: str, code: str | None, attrs: str, anaphoric: bool) -> str:
    """The token for one matched noun phrase of object ``name`` (facts its words state recorded):
    ``code`` the locator its words state, ``attrs`` its attribute words, ``anaphoric`` whether its
    determiner points back ("that cup", その) to the last instance of ``name`` said."""
    if anaphoric and name in r.last:
        return r.token(r.last[name])
    if code is None and not attrs and name in r.last:
        entity = r.last[name]
    else:
        entity = name if code is None else f"{name}@{code}"
    if code is not None:
        r.facts.add(locator_fact(name, code))
    for kind, value in _split_attrs(attrs, r.language):
        r.facts.add(f"{kind}({entity},{value})")
    r.last[name] = entity
    return r.token(entity)


def place(text: str, language: Language) -> str:
    """The place fact's destination for a {p} phrase ("upper board of the two-tier shelf")."""
    dests_ = dests(language)
    if text in dests_:
        return dests_[text]
    boards = {w: code for code, ws in language.lexicon.BOARD.items() for w in ws}
    for template in language.lexicon.PLACE_BOARD:
        regex = re.escape(template).replace(re.escape("{b}"), f"(?P<b>{alt(boards)})")
        regex = regex.replace(re.escape("{d}"), f"(?P<d>{alt(dests_)})")
        m = re.fullmatch(regex, text)
        if m:
            return f"{dests_[m.group('d')]}:{boards[m.group('b')]}"
    raise CaptionParseError(f"not a place: {text!r}")


def bare(entity: str | None) -> str:
    """The catalogue name of an entity ("apple" of "apple@left")."""
    return (entity or "").split("@")[0]


def find_target(r: Reader) -> str | None:
    """The target among the entities read so far (the sentence's first target name)."""
    return next((e for e in r.entities if e in TARGETS), None)


@dataclass
class Clauses:
    """The subject and object of the clause read last, for the next clause's omitted parts."""

    reader: Reader
    target: str | None = None
    subject: str | None = None
    obj: str | None = None
    previous: list[str] = field(default_factory=list)
    """The outcome facts of the clause read last, in the order its verb states them."""
    band: str = CERTAIN
    """The band of the clause read last (a clause that leaves out its modal shares it)."""

    def hedge(self, facts: Iterable[str], band: str) -> None:
        """Record that ``facts`` are said with the hedge of ``band`` (nothing for a certain one)."""
        if band in HEDGED:
            self.reader.facts.update(band_fact(band, f) for f in facts)

    def add(self, kinds: tuple[str, ...], subject: str, obj: str | None, agent: str | None, degree: str | None,
            order: str | None = None, band: str = CERTAIN):
        """Record one clause's facts; returns the (subject, object) a following clause may refer to.
        ``order`` is what the joiner before it claims (`bila_sim.language.fact_strings.ORDER_WORDS`):
        ``"then"`` (after every outcome of the previous clause) or ``"so"`` (caused by the previous
        clause's first outcome); a fused verb (kinds ``hit`` and a state) claims its own ``so``.
        ``band`` is the clause's (`bila_sim.language.bands`): its outcome facts' band facts."""
        r = self.reader
        said: list[str] = []
        obj = self.obj if obj == "it" else r.entity(obj) if obj and obj.startswith("#") else obj
        grammatical = (subject, obj)
        if kinds[0] == "passive":
            subject, obj = r.entity(agent), subject
            kinds = ("hit", *kinds[1:])
            grammatical = (obj, None)
        for kind in kinds:
            if kind == "hit":
                kind = "hit" if subject in ("hand", "forearm") or bare(subject) in TARGETS else "knocks"
                said.append(f"{kind}({subject},{obj})")
            elif kind == "lands_on":
                said.append(f"lands_on({subject},{obj})")
            else:
                said.append(f"{kind}({obj if len(kinds) > 1 else subject})")
        r.facts.update(said)
        if len(said) > 1:
            r.facts.add(f"so({said[0]};{said[1]})")
        if order == "then":
            r.facts.update(f"then({p};{q})" for p in self.previous for q in said)
        elif order == "so":
            if not self.previous:
                raise CaptionParseError("a causal word with no clause before it")
            r.facts.add(f"so({self.previous[0]};{said[0]})")
        self.previous = said
        self.hedge(said, band)
        self.band = band
        if degree is not None:
            r.facts.add(f"{degree}({subject},{obj})")
        return grammatical

    def place_fact(self, token: str, text: str) -> None:
        """Record the place fact of a {p} phrase said of ``token`` ("it": the target)."""
        target = self.target if token == "it" else self.reader.entity(token)
        self.reader.facts.add(f"place({target},{place(text, self.reader.language)})")


def lenient(template: str, slot: str) -> tuple[str, int]:
    """A (folded) template as a loose regex, any words matching ``slot`` in its slots, and its
    specificity (literal characters): what reads a model's sentence by the lexicon's phrases."""
    parts = _PLACEHOLDER.split(template)
    regex = re.escape(parts[0]) + "".join(slot + re.escape(parts[k + 1]) for k in range(1, len(parts), 2))
    # A slot at either end is dropped with the space beside it ("hit {o}" is "hit", then any words).
    regex = regex.removeprefix(slot).removesuffix(slot)
    space = re.escape(" ")
    while regex.startswith(space):
        regex = regex[len(space):]
    while regex.endswith(space):
        regex = regex[:-len(space)]
    return regex, sum(len(p.strip()) for p in parts[0::2])
