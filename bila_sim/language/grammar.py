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
   Hedges only from a likelihood (`bila_sim.language.bands`): each clause says its
   outcome with the band of its probability over the future's noisy rollouts
   ("will", "will probably", "might"; でしょう, おそらく, かもしれません), an
   outcome below the last band is unsaid with what it caused; without one nothing
   is hedged.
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
* band: ``band(likely;F)``, ``band(possible;F)``: a hedge says F (an outcome, ``safe``
  or ``clear`` fact) has that band's probability; in a caption written from a likelihood a
  fact said without a hedge is certain (`bila_sim.language.bands`).

``stated`` keeps the outcome indices.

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

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from bila_sim.errors import UnknownNameError
from bila_sim.facts import (
    STATES,
    TARGET_ID,
    Outcome,
    Thing,
    is_collision,
    primary_interaction,
)
from bila_sim.language.bands import (
    CERTAIN,
    HEDGED,
    POSSIBLE,
    Likelihood,
    band_of,
    check_likelihood,
    clear_probability,
    missing_consequences,
    outcome_bands,
    safe_probability,
)
from bila_sim.language.fact_strings import band_fact, order_fact, outcome_fact
from bila_sim.language.naming import Refs, pick, say
from bila_sim.language.registry import Language, codes, get
from bila_sim.world.catalog import DESTINATIONS, OBJECTS, ROOMS, get_destination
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
DEGREE_P = 0.95
"""Chance that a clause with a clearly hard or light contact says so."""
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
MAX_MISSING = 1
"""The most consequences the stored outcomes lack that one reference tells (`missing_consequences`)."""
_NAMED = {e.name for e in (*OBJECTS, *DESTINATIONS, *ROOMS)} | {"hand", "forearm"}
"""Everything a language has a display name for."""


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


def _told(outcomes: list[Outcome], said: set[int] | None) -> list[int]:
    """The indices of the outcomes a caption may tell: all, or those a likelihood leaves ``said``."""
    return list(range(len(outcomes))) if said is None else sorted(said)


def required(outcomes: list[Outcome], said: set[int] | None = None) -> set[int]:
    """What every caption of the episode states: the primary interaction, the first
    `REQUIRED_MAJORS` major consequences that befall its two objects, and their causes in a
    collision; the target's own change of state in a safe placement. With ``said`` (the outcomes a
    likelihood leaves said, closed under their causes) the same of those alone."""
    told = _told(outcomes, said)
    if not is_collision([outcomes[i] for i in told]):
        return {i for i in told if outcomes[i].subject == TARGET_ID and outcomes[i].kind in STATES}
    primary = told[_primary([outcomes[i] for i in told])]
    pair = {outcomes[primary].subject, outcomes[primary].object}
    majors = sorted((outcomes[i].step, i) for i in told if outcomes[i].kind in MAJOR and outcomes[i].subject in pair)
    return _with_causes(outcomes, {i for _, i in majors[:REQUIRED_MAJORS]} | {primary})


def assigned(outcomes: list[Outcome], reference: int, n_refs: int, said: set[int] | None = None) -> set[int]:
    """The major outcomes beyond `required` that reference ``reference`` of ``n_refs`` states, dealt
    out in step order so that every major outcome is in at least one reference of its episode."""
    told = _told(outcomes, said)
    if not is_collision([outcomes[i] for i in told]):
        return set()
    must = required(outcomes, said)
    rest = [i for i in told if outcomes[i].kind in MAJOR and i not in must]
    return set(rest[reference % n_refs::n_refs])


def _choose(outcomes: list[Outcome], rng: np.random.Generator, reference: int, n_refs: int,
            said: set[int] | None) -> set[int]:
    told = _told(outcomes, said)
    must = required(outcomes, said)
    if not is_collision([outcomes[i] for i in told]):
        return must
    must |= assigned(outcomes, reference, n_refs, said)
    extra = {i for i in told
             if i not in must and rng.random() < (FURTHER_P if outcomes[i].kind in MAJOR else OPTIONAL_P)}
    return _with_causes(outcomes, must | extra)


Clause = tuple[int, int]
"""(index of the outcome a clause states, index of its object's change of state told with the same
verb or -1)."""


def _clauses(outcomes: list[Outcome], chosen: set[int], rng: np.random.Generator,
             bands: list[str | None]) -> list[Clause]:
    """The chosen outcomes in telling order: the order they happened (the outcome list's, where a
    cause comes before what it caused), so that every clause is told no earlier than the one before.

    An interaction shares its verb with its object's change of state ("knocks the cup over") only
    when that change is evidenced, caused by it, the next chosen outcome and as likely (its
    ``bands``: one verb has one hedge): fusing it with a later one would tell the outcomes in
    between after it, out of time order."""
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
                    and bands[j] == bands[i] and rng.random() < FUSE_P):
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
    """The obstacles a safe sentence may say the target leaves untouched (as likely as ``safe``)."""
    mode: str = "collision"
    """What the sentence tells: ``collision`` (its clauses), ``safe`` (a placement that touches
    nothing, then the clauses, the target's own states) or ``place`` (only the placement: a
    likelihood left every outcome unsaid)."""
    bands: list[str] = field(default_factory=list)
    """Each clause's band (`bila_sim.language.bands`); all certain without a likelihood."""
    safe_band: str = CERTAIN
    """The band of a safe sentence's placement without contact."""
    whole: bool = False
    """Whether a hedge before the whole sentence says its one band (its clauses are then unmarked)."""
    facts: set[str] = field(default_factory=set)
    then_said: bool = False
    """Whether a sequence word is said already (one "then" a sentence reads better than several)."""
    and_said: bool = False
    """Whether a clause was joined to its subject's previous one by a bare "and" already."""
    joiners: set = field(default_factory=set)
    """The joiners said so far (`pick_joiner`)."""

    @property
    def collision(self) -> bool:
        """Whether the sentence tells its clauses alone (a collision's, or whatever a likelihood
        leaves of a safe placement's), not a safe placement first (`mode`)."""
        return self.mode == "collision"

    @property
    def placing(self) -> bool:
        """Whether the sentence says only that the target is placed (`mode` ``place``)."""
        return self.mode == "place"

    def claim(self, fact: str, band: str) -> None:
        """Record ``fact`` said with the hedge of ``band`` (its band fact too, when it is hedged)."""
        self.facts.add(fact)
        if band in HEDGED:
            self.facts.add(band_fact(band, fact))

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
        self.claim(outcome_fact(self.outcomes[i], self.refs.canon), self.bands[k])
        if fused >= 0:
            self.claim(outcome_fact(self.outcomes[fused], self.refs.canon), self.bands[k])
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
             rng: np.random.Generator, reference: int, n_refs: int, likelihood: Likelihood | None) -> Caption:
    """Reference ``reference`` of ``n_refs``: choose what to state (what a ``likelihood`` leaves said),
    order it, realise it in ``language`` with each clause's band."""
    bands = outcome_bands(outcomes, likelihood)
    said = None if likelihood is None else {i for i, band in enumerate(bands) if band is not None}
    chosen = _choose(outcomes, rng, reference, n_refs, said)
    clauses = _clauses(outcomes, chosen, rng, bands)
    refs = Refs(things, language, destination, rng)
    untouched = [t.id for t in things if t.id != TARGET_ID]
    mode, safe_band, told = ("collision" if is_collision(outcomes) else "safe"), CERTAIN, list(outcomes)
    if likelihood is not None:
        said = band_of(safe_probability(likelihood)) if mode == "safe" else None
        untouched = [j for j in untouched if band_of(clear_probability(j, likelihood)) == said]
        for outcome, band in _missing(outcomes, likelihood, things, reference, n_refs, said is not None):
            clauses.append((len(told), -1))
            told.append(outcome)
            bands.append(band)
        mode = "safe" if said is not None else "collision" if clauses else "place"
        safe_band = said or CERTAIN
    s = Sentence(told, clauses, refs, destination, board, rng, untouched, mode,
                 [bands[i] for i, _ in clauses], safe_band)
    text = language.sentence(s)
    stated = sorted({i for clause in clauses for i in clause if 0 <= i < len(outcomes)})
    return Caption(language.code, text, tuple(stated), tuple(sorted(s.facts | refs.facts)))


def _missing(outcomes: list[Outcome], likelihood: Likelihood, things: Sequence[Thing], reference: int, n_refs: int,
             safe: bool) -> list[tuple[Outcome, str]]:
    """The consequences the stored outcomes lack that reference ``reference`` of ``n_refs`` tells, told
    last: each certain or likely one, the possible ones dealt out among the references (at most
    `MAX_MISSING`); a safe sentence (``safe``) tells only the target's own changes of state."""
    found = [(o, band) for o, band in missing_consequences(outcomes, likelihood, {t.id for t in things})
             if not safe or (o.subject == TARGET_ID and o.kind in STATES)]
    possible = [f for f in found if f[1] == POSSIBLE]
    return ([f for f in found if f[1] != POSSIBLE] + possible[reference % n_refs::n_refs])[:MAX_MISSING]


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
             rng: np.random.Generator, n_refs: int = 5, likelihood: Likelihood | None = None) -> list[Caption]:
    """``n_refs`` references in each registered language, in registration order (`codes`), for one episode.

    ``things`` are the target and every obstacle as the head camera sees them
    (`bila_sim.world.view.scene_things`): names, attributes and locators come
    from them. ``board`` is the destination board the target is placed on.
    ``likelihood`` (`bila_sim.language.bands.Likelihood`: a future's probabilities,
    `bila_sim.episode.futures.Futures.probabilities`) hedges every clause by its band and leaves
    what is unlikely unsaid; without it the captions tell the outcomes as they happened.
    """
    if likelihood is not None:
        check_likelihood(likelihood)
    return [caption for language in map(get, codes())
            for caption in _references(
                lambda k, language=language: _caption(outcomes, things, destination, board, language, rng, k, n_refs,
                                                      likelihood), n_refs)]
