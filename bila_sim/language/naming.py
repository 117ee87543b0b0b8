"""Naming: the wordings a reference draws (`say`, `pick`) and the noun phrases of its instances (`Refs`).

Every noun phrase of a caption picks out one instance of the scene: a duplicated type by a
locator that is true of it and of no other instance of its type (`bila_sim.language.relations`),
or by order ("one of the apples", "the other apple") when nothing spatial tells them apart; a
unique type now and then by a true modifier. `Refs` decides each instance's locator and
attributes at its first mention and records the facts they state; what the phrase looks like is
the language's (`bila_sim.language.registry.Language.obstacle`). All randomness comes from the
``rng`` argument.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from functools import cache

import numpy as np

from bila_sim.facts import FOREARM_ID, HAND_ID, TARGET_ID, Thing
from bila_sim.language import relations
from bila_sim.language.registry import Language
from bila_sim.world.catalog import get_destination, get_object

MODIFIER_P = 0.15
"""Chance that a first mention of a unique-type obstacle says where it is (when something is clear)."""
SALIENT_LOCATOR_P = 0.8
"""Chance that a locator is the salient one (the first true one, in `_LOCATOR_ORDER`) rather than any true one."""
ZIPF_S = 1.5
"""Zipf exponent of `say`: 0 is uniform; at 1.5 the first of 40 wordings is said
about 40 % of the time, the last a few times in ten thousand."""
ORDINALS = ("first", "second", "third", "fourth", "fifth")
"""Order codes of the instances of a duplicated type that nothing spatial tells apart, by mention."""

_LOCATOR_ORDER = ("edge", "upper", "lower", "left", "right", "near", "far", "between", "next_to", "left_of",
                  "right_of", "behind", "front")
"""Locator codes, most noticeable first."""
_AGENT_NAMES = {HAND_ID: "hand", FOREARM_ID: "forearm"}


def pick(rng: np.random.Generator, options: Sequence):
    """One option, drawn uniformly from ``rng`` (the only source of randomness here)."""
    return options[int(rng.integers(len(options)))]


@cache
def _zipf(n: int) -> np.ndarray:
    weights = 1.0 / np.arange(1, n + 1) ** ZIPF_S
    return np.cumsum(weights / weights.sum())


def say(rng: np.random.Generator, options: Sequence):
    """One wording from a lexicon list, the earlier ones more often (Zipf, `ZIPF_S`): people
    share a few common phrasings and use the rest now and then, so that references agree on
    common words and still use the whole lexicon."""
    return options[min(int(np.searchsorted(_zipf(len(options)), rng.random(), side="right")), len(options) - 1)]


class Refs:
    """Names the instances of one sentence and collects the facts the names state.

    The first mention of an obstacle decides its locator (for a duplicated type
    one that picks it out, else an order word; for a unique type maybe a true
    modifier) and its attributes; later mentions repeat the locator or say
    "that apple", never a bare definite article for a duplicated type. What an
    obstacle's phrase looks like is the language's (`Language.obstacle`).
    """

    def __init__(self, things: Sequence[Thing], language: Language, destination: str,
                 rng: np.random.Generator) -> None:
        self.things = {t.id: t for t in things}
        self.language, self.rng, self.destination = language, rng, destination
        self.boards = len(get_destination(destination).boards)
        self.counts = Counter(t.name for t in things if t.id != TARGET_ID)
        self.codes: dict[int, str | None] = {}
        self.last: dict[str, int] = {}
        self.facts: set[str] = set()

    def canon(self, i: int) -> str:
        """The instance as the facts write it (its first mention decides the locator)."""
        if i in _AGENT_NAMES:
            return _AGENT_NAMES[i]
        name = self.things[i].name
        code = self.codes.get(i)
        return name if code is None else f"{name}@{code}"

    def __call__(self, i: int, forms: Sequence[str] | None = None) -> str:
        """A noun phrase for instance ``i``; ``forms`` overrides the target's first-mention frames."""
        lexicon = self.language.lexicon
        if i in _AGENT_NAMES:
            return say(self.rng, lexicon.AGENT[_AGENT_NAMES[i]])
        name = self.things[i].name
        x = self.language.display_name(name)
        again = i in self.codes
        if not again:
            self.codes[i] = None if i == TARGET_ID else self._choose_code(i)
        first = self._attributes(i, x) if not again else x
        if i == TARGET_ID:
            if again:
                return pick(self.rng, lexicon.TARGET_AGAIN).format(x=x)
            return say(self.rng, forms if forms is not None else lexicon.TARGET).format(x=first)
        phrase = self.language.obstacle(self, i, x, first, again)
        self.last[name] = i
        return phrase

    def _choose_code(self, i: int) -> str | None:
        t = self.things[i]
        things = list(self.things.values())
        if self.counts[t.name] > 1:
            found = relations.locators(t, things, self.boards)
            if found:
                return self._salient(found)
            used = [j for j in self.codes if j != i and self.things[j].name == t.name]
            if self.counts[t.name] == 2:
                return "other" if used else "first"
            return ORDINALS[len(used)]
        found = relations.modifiers(t, things, self.boards)
        salient = [c for c in found if c in ("edge", "upper", "lower")]
        if salient:  # what stands out is said by everyone
            return salient[0]
        if found and self.rng.random() < MODIFIER_P:
            return self._salient(found)
        return None

    def _salient(self, codes: list[str]) -> str:
        """Mostly the code a person notices first (the edge, the board, then left / right, ...)."""
        if self.rng.random() < SALIENT_LOCATOR_P:
            return min(codes, key=lambda c: _LOCATOR_ORDER.index(c.split(":")[0]))
        return pick(self.rng, codes)

    def _attributes(self, i: int, x: str) -> str:
        """``x`` with the attributes this mention states (facts recorded).

        Salience decides what is said, as every annotator mentions what stands
        out: the colour if the catalogue has one, else the material, else the
        size against the scene; it is said on every first mention, the next one
        in that order mostly too (the lexicon's ``SECOND_ATTRIBUTE_P``). The
        references of one episode thus share them, and a caption that does not
        look at the objects misses them.
        """
        kind = get_object(self.things[i].name)
        size = relations.size_word(self.things[i], list(self.things.values()))
        lexicon, said = self.language.lexicon, self.canon(i)
        found: list[tuple[str, str, str]] = []
        if kind.colour in lexicon.COLOUR:
            found.append(("colour", kind.colour, lexicon.COLOUR[kind.colour]))
        if kind.material:
            found.append(("material", kind.material, lexicon.MATERIAL[kind.material]))
        if size is not None:
            found.append(("size", size, pick(self.rng, lexicon.SIZE[size])))
        chosen = found[:1]
        if len(found) > 1 and self.rng.random() < lexicon.SECOND_ATTRIBUTE_P:
            chosen.append(found[1])
        order = ("size", "colour", "material")  # English adjective order; Japanese reads well in it too
        words = []
        for fact, value, word in sorted(chosen, key=lambda f: order.index(f[0])):
            words.append((fact, word))
            self.facts.add(f"{fact}({said},{value})")
        arrange = getattr(lexicon, "arrange_attributes", None)  # a language's own word order, if it has one
        if arrange is not None:
            return arrange(words, x)
        return lexicon.ATTRIBUTE_SEPARATOR.join([*(w for _, w in words), x])
