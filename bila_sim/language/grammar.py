"""Captions: one future-tense sentence per caption language about what a placement will do.

The captioning models see the scene before the robot acts and must say what
will happen, so every reference caption is a prediction: English in the future
tense ("will ..."), Japanese in non-past forms with varied endings. `describe`
writes several references per episode and registered language
(`bila_sim.language.registry`) from its `Outcome` list and the `Thing`s the
head camera shows; they differ in wording but share the episode's content
(attributes, where things are, how the target is placed), so that a model must
ground its words in the image to match them.

This module is the language-neutral half: what to say, in what order, and which
instance each noun phrase picks out with which locator and attributes. The
words are each language's own (its folder: ``en``, ``ja``): its lexicon, and
its ``realise`` module that turns a planned `Sentence` into text.

How a sentence is built
-----------------------
1. *What to say* (`_choose`). Every caption of a collision episode states its
   primary interaction and the first major consequence (``tips_over``,
   ``falls_off``, ``rolls``, ``knocks``) to befall its two objects (`required`);
   the other major consequences are dealt out among the references
   (`assigned`), so each is in at least one; other hits and pushes are kept by
   chance. The choice is closed under ``cause``: a chain is told from its beginning.
2. *In what order* (`_clauses`). The chosen outcomes in the order they happened
   (a cause before what it caused), so no clause is told before one it follows.
   An interaction and its object's change of state can share one verb ("knock
   over the cup") only when that cause is evidenced (`Outcome.evidenced`) and the
   change is the next thing told: the fused verb claims the cause.
3. *How to say it* (each language's ``realise.sentence``). A frame for the
   first clause (plain, "When the robot lowers ...", passive), joiners for the
   rest. Sequence words ("then", "after which", 〜てから, その後) only where the
   later clause's step is after the earlier's (`Sentence.later`; "after a while",
   しばらくして, only after `LONG_GAP`); causal ones ("so", "causing", ので, ため,
   その結果) only when the clause's outcome is evidenced, the previous clause
   states its cause and it comes no earlier (`Sentence.causal`); otherwise a
   neutral "and" / te-form. Each such word states a fact (`Sentence.order_fact`).
   Degree words ("hard", "lightly", 強く, 軽く) only where the struck object's
   jolt says so (`Outcome.speed` against `HARD_SPEED`, `LIGHT_SPEED`: what a
   person sees, not the impulse, which grows with how long a contact lasts).
   Hedges ("probably", たぶん) are free.
   Objects are named (`Refs`) with catalogue attributes (colour, material, size
   relative to the scene's other objects) and locators from
   `bila_sim.language.relations`.

Facts
-----
`Caption.facts` is the sorted tuple of every fact the sentence states, as
canonical strings (written and split by `bila_sim.language.fact_strings`) that
`bila_sim.language.parse.caption_facts` recovers from the text alone. An object
is written as its catalogue name, plus ``@code`` when the sentence names it with
a locator (``apple@left``, ``apple@behind:book``,
``vase@edge``, ``cup@upper``, ``apple@first``); the robot as ``hand`` /
``forearm``. Then:

* outcomes: ``hit(S,O)`` (S the target, ``hand`` or ``forearm``), ``knocks(S,O)``,
  ``lands_on(S,O)``, ``tips_over(X)``, ``falls_off(X)``, ``rolls(X)``, ``pushed(X)``;
* attributes: ``colour(X,red)``, ``material(X,glass)``, ``size(X,small|big)``;
* referring expressions: ``ref(N,left|right|near|far|first|other|second|...)``,
  ``behind(N,B)``, ``front(N,B)``, ``left_of(N,B)``, ``right_of(N,B)``,
  ``next_to(N,B)``, ``between(N,A,B)``, ``edge(N)``, ``board(N,upper|lower)`` (N,
  A, B bare names);
* degree: ``hard(S,O)``, ``light(S,O)`` of an interaction;
* placement: ``place(T,desk)`` or ``place(T,two_board_shelf:upper)``; safe
  sentences add ``safe(T)`` and ``clear(T,O)`` for an obstacle said untouched.

* order: ``then(P;Q)`` (a sequence word says Q comes after P) and ``so(P;Q)`` (a
  causal word or a fused verb says P caused Q), P and Q outcome facts.

Hedges are not facts. ``stated`` keeps the outcome indices.

Truthfulness
------------
Each clause comes from one outcome (or an interaction and its own consequence)
and names only its subject and object, besides the target and destination. A
duplicated obstacle type is always named with a locator that is true of it and
of no other instance of its type, or, when nothing spatial tells them apart, by
order ("one of the apples", "the other apple"). Safe episodes (no hit, no
lands_on) say the target is placed without touching anything, plus what
becomes of the target itself. `required` gives the outcomes every caption of an
episode states. All randomness comes from the ``rng`` argument.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from bila_sim.errors import UnknownNameError
from bila_sim.facts import (
    FOREARM_ID,
    HAND_ID,
    STATES,
    TARGET_ID,
    Outcome,
    Thing,
    is_collision,
    primary_interaction,
)
from bila_sim.language import relations
from bila_sim.language.fact_strings import order_fact, outcome_fact
from bila_sim.language.registry import Language, codes, get
from bila_sim.world.catalog import DESTINATIONS, OBJECTS, ROOMS, get_destination, get_object
from bila_sim.world.physics import TIMESTEP

MAJOR = ("tips_over", "falls_off", "rolls", "knocks")
"""Consequences every collision caption states when they are the first to befall the two objects
of the primary interaction (as an annotator tells what happens to them first); the rest are said
by chance (`FURTHER_P`), so that long chains do not make long sentences."""
REQUIRED_MAJORS = 1
"""How many of those (the first, by step) every caption states."""
FURTHER_P = 0.05
"""Chance that a reference states any other major consequence."""
OPTIONAL_P = 0.03
"""Chance that a reference states a minor outcome (another hit, a push)."""
FUSE_P = 0.75
"""Chance that an interaction and its object's (evidenced) change of state share one verb."""
MODIFIER_P = 0.15
"""Chance that a first mention of a unique-type obstacle says where it is (when something is clear)."""
SALIENT_LOCATOR_P = 0.8
"""Chance that a locator is the salient one (the first true one, in `_LOCATOR_ORDER`) rather than any true one."""
DEGREE_P = 0.95
"""Chance that a clause with a clearly hard or light contact says so."""
HEDGE_P = 0.06
"""Chance of a hedge ("probably", たぶん), which each language's realiser draws last."""
ZIPF_S = 1.5
"""Zipf exponent of `say`: 0 is uniform; at 1.5 the first of 40 wordings is said
about 40 % of the time, the last a few times in ten thousand."""
HARD_SPEED = 0.4
"""Speed change (m/s) of the struck object at or above which a contact is said to be hard."""
LIGHT_SPEED = 0.03
"""Speed change (m/s) of the struck object at or below which a contact is said to be light."""
MAX_DRAWS = 200
"""Draws per reference when it must differ from the earlier ones."""
EXTRA_DRAWS = 20
"""Draws spent looking for a new text beyond the guaranteed three."""
FIXED_CONSEQUENCE = "tips_over"
"""The consequence `template_caption` says unless told another."""
LONG_GAP = 0.5
"""Seconds between two clauses' outcomes from which "after a while" (しばらくして) is true."""
ORDINALS = ("first", "second", "third", "fourth", "fifth")
"""Order codes of the instances of a duplicated type that nothing spatial tells apart, by mention."""

_LOCATOR_ORDER = ("edge", "upper", "lower", "left", "right", "near", "far", "between", "next_to", "left_of",
                  "right_of", "behind", "front")
"""Locator codes, most noticeable first."""
_NAMED = {e.name for e in (*OBJECTS, *DESTINATIONS, *ROOMS)} | {"hand", "forearm"}
"""Everything a language has a display name for."""
_AGENT_NAMES = {HAND_ID: "hand", FOREARM_ID: "forearm"}


@dataclass(frozen=True)
class Caption:
    """One reference sentence, the indices (into the outcome list) of the outcomes it states,
    and the canonical strings of every fact it states (see the module docstring)."""

    lang: str
    text: str
    stated: tuple[int, ...]
    facts: tuple[str, ...] = ()


def display_name(name: str, lang: str) -> str:
    """How language ``lang`` names a catalogue entry (object, destination, room, ``"hand"``, ``"forearm"``)."""
    language = get(lang)
    if name not in _NAMED:
        raise UnknownNameError("object or destination", name, _NAMED)
    return language.display_name(name)


def template_caption(lang: str, target: str, obstacle: str, consequence: str = FIXED_CONSEQUENCE,
                     whose: str = "target") -> str:
    """The data card's fixed template caption in ``lang``: ``consequence`` befalls the target or, with
    ``whose="obstacle"``, the obstacle; filled with display names and the language's phrase for
    ``consequence``. What the template and blind baselines say, so a plain lexicon lookup."""
    templates = get(lang).templates
    template = {"target": templates.target, "obstacle": templates.obstacle}[whose]
    return template.format(target=display_name(target, lang), obstacle=display_name(obstacle, lang),
                           consequence=templates.consequences[consequence])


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


# ---- naming instances -------------------------------------------------------------------------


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


# ---- what to say, in what order ---------------------------------------------------------------


def _primary(outcomes: list[Outcome]) -> int:
    found = primary_interaction(outcomes)
    if found is None:
        raise ValueError("a collision episode has a hit or a lands_on")
    return found


def _with_causes(outcomes: list[Outcome], chosen: set[int]) -> set[int]:
    """``chosen`` and every interaction that led to one of them: chains are told from the start."""
    closed, todo = set(), list(chosen)
    while todo:
        i = todo.pop()
        if i in closed or not 0 <= i < len(outcomes):
            continue
        closed.add(i)
        todo.append(outcomes[i].cause)
    return closed


def required(outcomes: list[Outcome]) -> set[int]:
    """What every caption of the episode states: the primary interaction, the first
    `REQUIRED_MAJORS` major consequences that befall its two objects, and their causes in a
    collision; the target's own change of state in a safe placement."""
    if not is_collision(outcomes):
        return {i for i, o in enumerate(outcomes) if o.subject == TARGET_ID and o.kind in STATES}
    primary = _primary(outcomes)
    pair = {outcomes[primary].subject, outcomes[primary].object}
    majors = sorted((o.step, i) for i, o in enumerate(outcomes) if o.kind in MAJOR and o.subject in pair)
    return _with_causes(outcomes, {i for _, i in majors[:REQUIRED_MAJORS]} | {primary})


def assigned(outcomes: list[Outcome], reference: int, n_refs: int) -> set[int]:
    """The major outcomes beyond `required` that reference ``reference`` of ``n_refs`` states, dealt
    out in step order so that every major outcome is in at least one reference of its episode."""
    if not is_collision(outcomes):
        return set()
    must = required(outcomes)
    rest = [i for i, o in enumerate(outcomes) if o.kind in MAJOR and i not in must]
    return set(rest[reference % n_refs::n_refs])


def _choose(outcomes: list[Outcome], rng: np.random.Generator, reference: int, n_refs: int) -> set[int]:
    must = required(outcomes)
    if not is_collision(outcomes):
        return must
    must |= assigned(outcomes, reference, n_refs)
    extra = {i for i, o in enumerate(outcomes)
             if i not in must and rng.random() < (FURTHER_P if o.kind in MAJOR else OPTIONAL_P)}
    return _with_causes(outcomes, must | extra)


Clause = tuple[int, int]
"""(index of the outcome a clause states, index of its object's change of state told with the same
verb or -1)."""


def _clauses(outcomes: list[Outcome], chosen: set[int], rng: np.random.Generator) -> list[Clause]:
    """The chosen outcomes in telling order: the order they happened (the outcome list's, where a
    cause comes before what it caused), so that every clause is told no earlier than the one before.

    An interaction shares its verb with its object's change of state ("knocks the cup over") only
    when that change is evidenced, caused by it, and the next chosen outcome: fusing it with a
    later one would tell the outcomes in between after it, out of time order."""
    order: list[Clause] = []
    todo = sorted(chosen)
    while todo:
        i = todo.pop(0)
        o = outcomes[i]
        fused = -1
        if todo and o.kind in ("hit", "knocks"):
            j = todo[0]
            n = outcomes[j]
            if (n.subject == o.object and n.kind in STATES and n.cause == i and n.evidenced
                    and rng.random() < FUSE_P):
                fused = todo.pop(0)
        order.append((i, fused))
    return order


def interaction_strength(outcomes: list[Outcome], i: int) -> str | None:
    """'hard' or 'light' for interaction ``i`` when the jolt it gave what it struck says so
    (`Outcome.speed` against `HARD_SPEED` and `LIGHT_SPEED`)."""
    o = outcomes[i]
    if o.kind not in ("hit", "knocks"):
        return None
    if o.speed >= HARD_SPEED:
        return "hard"
    return "light" if o.speed <= LIGHT_SPEED else None


@dataclass
class Sentence:
    """The plan of one sentence and what a language's realiser shares while writing it: the
    clauses in telling order, the namer of instances, the facts said so far, and the checks that
    keep sequence, causal and degree words true."""

    outcomes: list[Outcome]
    clauses: list[Clause]
    refs: Refs
    dest: str
    board: int
    rng: np.random.Generator
    untouched: list[int]
    """The obstacles, which a safe sentence may say the target leaves untouched."""
    facts: set[str] = field(default_factory=set)
    then_said: bool = False
    """Whether a sequence word is said already (one "then" a sentence reads better than several)."""
    and_said: bool = False
    """Whether a clause was joined to its subject's previous one by a bare "and" already."""
    joiners: set = field(default_factory=set)
    """The joiners said so far (`pick_joiner`)."""

    @property
    def collision(self) -> bool:
        """Whether the episode is a collision one (else the sentence is a safe placement's)."""
        return is_collision(self.outcomes)

    def pick(self, options: Sequence):
        return pick(self.rng, options)

    def pick_joiner(self, options: Sequence):
        """A joiner between clauses, one not said yet in this sentence where there is one ("X, plus
        Y, plus Z" and 次に…次に read as a list read aloud)."""
        fresh = [o for o in options if o not in self.joiners]
        choice = pick(self.rng, fresh or options)
        self.joiners.add(choice)
        return choice

    def say(self, options: Sequence):
        return say(self.rng, options)

    def outcome(self, k: int) -> Outcome:
        return self.outcomes[self.clauses[k][0]]

    def _steps(self, k: int) -> list[int]:
        return [self.outcomes[j].step for j in self.clauses[k] if j >= 0]

    def later(self, k: int) -> bool:
        """Whether clause ``k`` happens after every outcome of clause ``k - 1`` (so "then" is true)."""
        return min(self._steps(k)) > max(self._steps(k - 1))

    def gap(self, k: int) -> float:
        """Seconds from the last outcome of clause ``k - 1`` to the first of clause ``k`` (a word
        like "after a while" / しばらくして needs `LONG_GAP`)."""
        return (min(self._steps(k)) - max(self._steps(k - 1))) * TIMESTEP

    def causal(self, k: int) -> bool:
        """Whether clause ``k`` may be joined by a causal word: its outcome's cause is evidenced,
        stated by clause ``k - 1``, and no later than anything clause ``k - 1`` states (a cause told
        with "so" reads as coming first)."""
        o = self.outcome(k)
        if o.kind == "lands_on":  # landing on what it hit is that contact told again, not what it caused
            return False
        return o.evidenced and o.cause in self.clauses[k - 1] and min(self._steps(k)) >= max(self._steps(k - 1))

    def order_fact(self, k: int, word: str) -> None:
        """Record what a joiner word before clause ``k`` claims: ``"then"`` (a sequence word: clause
        ``k`` after every outcome of clause ``k - 1``) or ``"so"`` (a causal word: the previous clause's
        outcome that caused clause ``k``'s did so). Names must be decided by now."""
        if word == "then":
            for p in self.clauses[k - 1]:
                for q in self.clauses[k]:
                    if p >= 0 and q >= 0:
                        self.facts.add(order_fact("then", self.outcomes, p, q, self.refs.canon))
        elif word == "so":
            o = self.outcome(k)
            self.facts.add(order_fact("so", self.outcomes, o.cause, self.clauses[k][0], self.refs.canon))
        else:
            raise ValueError(f"unknown order word {word!r}: 'then' or 'so'")

    def state(self, k: int) -> None:
        """Record the facts of clause ``k``'s outcomes (names decided by now); a fused verb ("knock
        the cup over") claims the interaction caused the change of state, an ``so`` fact."""
        i, fused = self.clauses[k]
        self.facts.add(outcome_fact(self.outcomes[i], self.refs.canon))
        if fused >= 0:
            self.facts.add(outcome_fact(self.outcomes[fused], self.refs.canon))
            self.facts.add(order_fact("so", self.outcomes, i, fused, self.refs.canon))

    def degree(self, k: int) -> str | None:
        """The degree clause ``k`` states, drawn now (its fact recorded), or None."""
        o = self.outcome(k)
        if o.kind not in ("hit", "knocks"):
            return None
        strength = interaction_strength(self.outcomes, self.clauses[k][0])
        if strength is None or self.rng.random() >= DEGREE_P:
            return None
        return strength

    def degree_fact(self, k: int, strength: str) -> None:
        o = self.outcome(k)
        self.facts.add(f"{strength}({self.refs.canon(o.subject)},{self.refs.canon(o.object)})")

    def place(self) -> str:
        """The destination as a place ({p}), with its board on a shelf (fact recorded)."""
        dest = get_destination(self.dest)
        language = self.refs.language
        name = language.display_name(self.dest)
        target = self.refs.canon(TARGET_ID)
        if len(dest.boards) > 1 and self.rng.random() < 0.7:
            code = "upper" if self.board == len(dest.boards) - 1 else "lower"
            self.facts.add(f"place({target},{self.dest}:{code})")
            board = self.pick(language.lexicon.BOARD[code])
            return self.pick(language.lexicon.PLACE_BOARD).format(b=board, d=name)
        self.facts.add(f"place({target},{self.dest})")
        return name


# ---- the public entry points ------------------------------------------------------------------


def _caption(outcomes: list[Outcome], things: Sequence[Thing], destination: str, board: int, language: Language,
             rng: np.random.Generator, reference: int, n_refs: int) -> Caption:
    """Reference ``reference`` of ``n_refs``: choose what to state, order it, realise it in ``language``."""
    chosen = _choose(outcomes, rng, reference, n_refs)
    clauses = _clauses(outcomes, chosen, rng)
    refs = Refs(things, language, destination, rng)
    untouched = [t.id for t in things if t.id != TARGET_ID]
    s = Sentence(outcomes, clauses, refs, destination, board, rng, untouched)
    text = language.sentence(s)
    stated = sorted({i for clause in clauses for i in clause if i >= 0})
    return Caption(language.code, text, tuple(stated), tuple(sorted(s.facts | refs.facts)))


def _references(make: Callable[[int], Caption], n_refs: int) -> list[Caption]:
    """``n_refs`` captions, reference ``k`` from ``make(k)``: the first min(3, n_refs) all different,
    the rest different too unless ``EXTRA_DRAWS`` draws find no new text."""
    need, refs = min(3, n_refs), []
    for k in range(n_refs):
        for _ in range(MAX_DRAWS if k < need else EXTRA_DRAWS):
            caption = make(k)
            if caption.text not in {r.text for r in refs}:
                break
        else:
            if k < need:
                raise RuntimeError("the caption grammar ran out of variants; it has too few synonyms")
        refs.append(caption)
    return refs


def describe(outcomes: list[Outcome], things: Sequence[Thing], destination: str, board: int,
             rng: np.random.Generator, n_refs: int = 5) -> list[Caption]:
    """``n_refs`` references in each registered language, in registration order (`codes`), for one episode.

    ``things`` are the target and every obstacle as the head camera sees them
    (`bila_sim.world.view.scene_things`): names, attributes and locators come
    from them. ``board`` is the destination board the target is placed on.
    """
    return [caption for language in map(get, codes())
            for caption in _references(
                lambda k, language=language: _caption(outcomes, things, destination, board, language, rng, k, n_refs),
                n_refs)]
