"""Captions: one future-tense sentence, in English or Japanese, about what a placement will do.

The captioning models see the scene before the robot acts and must say what
will happen, so every reference caption is a prediction: English in the future
tense ("will ..."), Japanese in non-past forms with varied endings. `describe`
writes several references per episode from its `Outcome` list and the `Thing`s
the head camera shows; they differ in wording but share the episode's content
(attributes, where things are, how the target is placed), so that a model must
ground its words in the image to match them.

How a sentence is built
-----------------------
1. *What to say* (`_choose`). A collision episode must state its primary
   interaction and every major consequence (``tips_over``, ``falls_off``,
   ``rolls``, ``knocks``); other hits and pushes are kept by chance. The choice
   is closed under ``cause``: a chain is told from its beginning.
2. *In what order* (`_clauses`). The chosen outcomes form a forest by ``cause``,
   read depth first with roots and children in step order. An interaction and
   its object's change of state can share one verb ("knock over the cup") only
   when that cause is evidenced (`Outcome.evidenced`): the fused verb claims it.
3. *How to say it* (`_english`, `_japanese`). A frame for the first clause
   (plain, "When the robot lowers ...", passive), joiners for the rest. Sequence
   words ("then", "after which", 〜てから, その後) only where the later clause's
   step is after the earlier's; causal ones ("so", "causing", ので, ため,
   その結果) only when the clause's outcome is evidenced and the previous clause
   states its cause; otherwise a neutral "and" / te-form. Degree words ("hard",
   "lightly", 強く, 軽く) only where the evidence impulse says so
   (`HARD_IMPULSE`, `LIGHT_IMPULSE`). Hedges ("probably", たぶん) are free.
   Objects are named with catalogue attributes (colour, material, size relative
   to the scene's other objects) and locators from `bila_sim.language.relations`.

Facts
-----
`Caption.facts` is the sorted tuple of every fact the sentence states, as
canonical strings that `bila_sim.language.parse.caption_facts` recovers from the
text alone. An object is written as its catalogue name, plus ``@code`` when the
sentence names it with a locator (``apple@left``, ``apple@behind:book``,
``vase@edge``, ``cup@upper``, ``apple@first``); the robot as ``hand`` /
``forearm``. Then:

* outcomes: ``hit(S,O)`` (S the target, ``hand`` or ``forearm``), ``knocks(S,O)``,
  ``lands_on(S,O)``, ``tips_over(X)``, ``falls_off(X)``, ``rolls(X)``, ``pushed(X)``;
* attributes: ``colour(X,red)``, ``material(X,glass)``, ``size(X,small|big)``;
* referring expressions: ``ref(N,left|right|near|far|first|other|second|...)``,
  ``behind(N,B)``, ``front(N,B)``, ``left_of(N,B)``, ``right_of(N,B)``,
  ``next_to(N,B)``, ``edge(N)``, ``board(N,upper|lower)`` (N, B bare names);
* degree: ``hard(S,O)``, ``light(S,O)`` of an interaction;
* placement: ``place(T,desk)`` or ``place(T,two_board_shelf:upper)``; safe
  sentences add ``safe(T)`` and ``clear(T,O)`` for an obstacle said untouched.

Hedges, sequence and causal words are not facts (they are checked against the
outcome steps and evidence when written). ``stated`` keeps the outcome indices.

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

from bila_sim.errors import ConfigError, UnknownNameError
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
from bila_sim.language import relations, words
from bila_sim.language.words import JaVerb
from bila_sim.world.catalog import DESTINATIONS, OBJECTS, get_destination, get_object

LANGS = ("en", "ja")
"""Caption languages, in the order `describe` writes them."""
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
SECOND_P = {"en": 0.9, "ja": 0.5}
"""Chance that a first mention states the next attribute in salience order too ("the red wooden bowl");
less often in Japanese, where a stack of の-phrases (赤い木製のお椀) reads heavier."""
MODIFIER_P = 0.15
"""Chance that a first mention of a unique-type obstacle says where it is (when something is clear)."""
SALIENT_LOCATOR_P = 0.8
"""Chance that a locator is the salient one (the first true one, in `_LOCATOR_ORDER`) rather than any true one."""
DEGREE_P = 0.95
"""Chance that a clause with a clearly hard or light contact says so."""
HEDGE_P = 0.06
"""Chance of a hedge ("probably", たぶん)."""
SHORT_ENDING_P = 0.85
"""Chance that a Japanese sentence ends in one of the short endings (でしょう, はずです, ...)."""
ZIPF_S = 1.5
"""Zipf exponent of `_say`: 0 is uniform; at 1.5 the first of 40 wordings is said
about 40 % of the time, the last a few times in ten thousand."""
TAIL_P = 0.08
"""Chance that a plain English sentence about the target says how it is placed ("as the robot lowers it")."""
HARD_IMPULSE = 0.8
"""Evidence impulse (N s) at or above which a contact is said to be hard (about the top quarter of
the evidenced contacts in generated episodes; the median is about 0.4)."""
LIGHT_IMPULSE = 0.1
"""Evidence impulse (N s) at or below which a contact is said to be light (about the bottom fifth)."""
MAX_DRAWS = 200
"""Draws per reference when it must differ from the earlier ones."""
EXTRA_DRAWS = 20
"""Draws spent looking for a new text beyond the guaranteed three."""

_LOCATOR_ORDER = ("edge", "upper", "lower", "left", "right", "near", "far", "next_to", "left_of", "right_of",
                  "behind", "front")
"""Locator codes, most noticeable first."""
_ENTRIES = {e.name: e for e in (*OBJECTS, *DESTINATIONS)}
_EN_SPECIAL = {"rubiks_cube": "Rubik's cube", "tv_remote": "TV remote",
               "two_board_shelf": "two-tier shelf", "hand": "robot's hand", "forearm": "robot's arm"}
_JA_AGENT = {"hand": "ロボットの手", "forearm": "ロボットの腕"}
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
    """How a caption names a catalogue entry (object, destination, ``"hand"``, ``"forearm"``)."""
    if lang not in LANGS:
        raise ConfigError(f"unknown caption language {lang!r}; use one of {', '.join(LANGS)}")
    if name not in _ENTRIES and name not in _JA_AGENT:
        raise UnknownNameError("object or destination", name, [*_ENTRIES, *_JA_AGENT])
    if lang == "en":
        return _EN_SPECIAL.get(name, name.replace("_", " "))
    return _JA_AGENT.get(name) or _ENTRIES[name].name_ja


def plural(x: str) -> str:
    """English plural of a display name (the last word)."""
    return x + ("es" if x.endswith(("s", "x", "ch", "sh")) else "s")


def _pick(rng: np.random.Generator, options: Sequence):
    """One option, drawn uniformly from ``rng`` (the only source of randomness here)."""
    return options[int(rng.integers(len(options)))]


@cache
def _zipf(n: int) -> np.ndarray:
    weights = 1.0 / np.arange(1, n + 1) ** ZIPF_S
    return np.cumsum(weights / weights.sum())


def _say(rng: np.random.Generator, options: Sequence):
    """One wording from a lexicon list, the earlier ones more often (Zipf, `ZIPF_S`): people
    share a few common phrasings and use the rest now and then, so that references agree on
    common words and still use the whole lexicon."""
    return options[min(int(np.searchsorted(_zipf(len(options)), rng.random(), side="right")), len(options) - 1)]


_GODAN = {"る": ("り", "って"), "う": ("い", "って"), "つ": ("ち", "って"), "く": ("き", "いて"),
          "す": ("し", "して"), "む": ("み", "んで"), "ぶ": ("び", "んで"), "ぬ": ("に", "んで"),
          "ぐ": ("ぎ", "いで")}


def conjugate(verb: str, cls: str) -> tuple[str, str]:
    """(連用形, て形) of a verb, enough for the joiners and the ます ending."""
    if cls == "s":
        return verb[:-2] + "し", verb[:-2] + "して"
    if cls == "i":
        return verb[:-1], verb[:-1] + "て"
    if verb.endswith("いく"):  # 行く is the one irregular godan verb: 行って
        return verb[:-1] + "き", verb[:-1] + "って"
    renyou, te = _GODAN[verb[-1]]
    return verb[:-1] + renyou, verb[:-1] + te


def locator_fact(name: str, code: str) -> str:
    """The fact a locator states about an instance of ``name`` (see the module docstring)."""
    if ":" in code:
        rel, other = code.split(":")
        return f"{rel}({name},{other})"
    if code == "edge":
        return f"edge({name})"
    if code in ("upper", "lower"):
        return f"board({name},{code})"
    return f"ref({name},{code})"


# ---- naming instances -------------------------------------------------------------------------


class _Refs:
    """Names the instances of one sentence and collects the facts the names state.

    The first mention of an obstacle decides its locator (for a duplicated type
    one that picks it out, else an order word; for a unique type maybe a true
    modifier) and its attributes; later mentions repeat the locator or say
    "that apple", never a bare definite article for a duplicated type.
    """

    def __init__(self, things: Sequence[Thing], lang: str, destination: str, rng: np.random.Generator) -> None:
        self.things = {t.id: t for t in things}
        self.lang, self.rng, self.destination = lang, rng, destination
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
        en = self.lang == "en"
        if i in _AGENT_NAMES:
            return _say(self.rng, (words.EN_AGENT if en else words.JA_AGENT)[_AGENT_NAMES[i]])
        name = self.things[i].name
        x = display_name(name, self.lang)
        again = i in self.codes
        if not again:
            self.codes[i] = None if i == TARGET_ID else self._choose_code(i)
        first = self._attributes(i, x) if not again else x
        if i == TARGET_ID:
            if again:
                return _pick(self.rng, ("the {x}",) if en else ("{x}", "その{x}")).format(x=x)
            options = forms if forms is not None else (words.EN_TARGET if en else words.JA_TARGET)
            return _say(self.rng, options).format(x=first)
        phrase = self._obstacle(i, name, x, first, again)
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
            return words.ORDINALS[len(used)]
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
        return _pick(self.rng, codes)

    def _attributes(self, i: int, x: str) -> str:
        """``x`` with the attributes this mention states (facts recorded).

        Salience decides what is said, as every annotator mentions what stands
        out: the colour if the catalogue has one, else the material, else the
        size against the scene; it is said on every first mention, the next one
        in that order mostly too (`SECOND_P`). The references of one episode thus
        share them, and a caption that does not look at the objects misses them.
        """
        kind = get_object(self.things[i].name)
        size = relations.size_word(self.things[i], list(self.things.values()))
        en, said = self.lang == "en", self.canon(i)
        colours = words.EN_COLOUR if en else words.JA_COLOUR
        found: list[tuple[str, str, str]] = []
        if kind.colour in colours:
            found.append(("colour", kind.colour, colours[kind.colour]))
        if kind.material:
            found.append(("material", kind.material, (words.EN_MATERIAL if en else words.JA_MATERIAL)[kind.material]))
        if size is not None:
            found.append(("size", size, _pick(self.rng, (words.EN_SIZE if en else words.JA_SIZE)[size])))
        chosen = found[:1]
        if len(found) > 1 and self.rng.random() < SECOND_P[self.lang]:
            chosen.append(found[1])
        order = ("size", "colour", "material")  # English adjective order; Japanese reads well in it too
        parts = []
        for fact, value, word in sorted(chosen, key=lambda f: order.index(f[0])):
            parts.append(word)
            self.facts.add(f"{fact}({said},{value})")
        return (" " if en else "").join([*parts, x])

    def _obstacle(self, i: int, name: str, x: str, first: str, again: bool) -> str:
        en, code = self.lang == "en", self.codes[i]
        if again and self.last.get(name) == i and self.rng.random() < 0.5:
            return ("that {x}" if en else "その{x}").format(x=x)
        if again and self.counts[name] == 1:  # its locator only added detail: said once is enough
            return ("the " + x) if en else x
        if code is None:
            return ("the " + first) if en else first
        if code in words.EN_ORDINAL:
            self.facts.add(locator_fact(name, code))
            if not again and code == "first" and self.counts[name] == 2:
                form = words.EN_FIRST_OF_TWO if en else words.JA_FIRST_OF_TWO
            else:
                form = (words.EN_ORDINAL if en else words.JA_ORDINAL)[code][1 if again else 0]
            return form.format(x=first, xs=plural(first))
        self.facts.add(locator_fact(name, code))
        rel, _, other = code.partition(":")
        if en and rel in words.EN_TWO and self.counts[name] == 2 and self.rng.random() < 0.4:
            return words.EN_TWO[rel].format(xs=plural(first))
        table = words.EN_LOCATOR if en else words.JA_LOCATOR
        phrase = _say(self.rng, table[rel]).format(b=display_name(other, self.lang) if other else "",
                                                     d=display_name(self.destination, self.lang))
        return f"the {first}{phrase}" if en else phrase + first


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


def _choose(outcomes: list[Outcome], rng: np.random.Generator) -> set[int]:
    must = required(outcomes)
    if not is_collision(outcomes):
        return must
    extra = {i for i, o in enumerate(outcomes)
             if i not in must and rng.random() < (FURTHER_P if o.kind in MAJOR else OPTIONAL_P)}
    return _with_causes(outcomes, must | extra)


Clause = tuple[int, int]
"""(index of the outcome a clause states, index of its object's change of state told with the same
verb or -1)."""


def _clauses(outcomes: list[Outcome], chosen: set[int], rng: np.random.Generator) -> list[Clause]:
    """The chosen outcomes in telling order: depth first along ``cause``, in step order."""
    children: dict[int, list[int]] = {i: [] for i in [-1, *sorted(chosen)]}
    for i in sorted(chosen):
        children[outcomes[i].cause if outcomes[i].cause in chosen else -1].append(i)
    order: list[Clause] = []

    def visit(i: int) -> None:
        o = outcomes[i]
        kids = sorted(children[i], key=lambda j: (outcomes[j].step, j))
        fusable = [j for j in kids if outcomes[j].subject == o.object and outcomes[j].kind in STATES
                   and outcomes[j].evidenced]
        fused = -1
        if o.kind in ("hit", "knocks") and fusable and rng.random() < FUSE_P:
            fused = fusable[0]
            kids.remove(fused)
        order.append((i, fused))
        for j in kids:
            visit(j)

    for r in sorted(children[-1], key=lambda j: (outcomes[j].step, j)):
        visit(r)
    return order


def interaction_strength(outcomes: list[Outcome], i: int) -> str | None:
    """'hard' or 'light' for interaction ``i`` when the evidence of what it caused says so."""
    impulses = [o.impulse for o in outcomes if o.evidenced and o.cause == i]
    if not impulses:
        return None
    if max(impulses) >= HARD_IMPULSE:
        return "hard"
    return "light" if max(impulses) <= LIGHT_IMPULSE else None


@dataclass
class _Ctx:
    """What the realisers of one sentence share."""

    outcomes: list[Outcome]
    clauses: list[Clause]
    refs: _Refs
    dest: str
    board: int
    rng: np.random.Generator
    facts: set[str] = field(default_factory=set)
    then_said: bool = False
    """Whether a sequence word is said already (one "then" a sentence reads better than several)."""
    and_said: bool = False
    """Whether a clause was joined to its subject's previous one by a bare "and" already."""

    def pick(self, options: Sequence):
        return _pick(self.rng, options)

    def say(self, options: Sequence):
        return _say(self.rng, options)

    def outcome(self, k: int) -> Outcome:
        return self.outcomes[self.clauses[k][0]]

    def later(self, k: int) -> bool:
        """Whether clause ``k`` happens after clause ``k - 1`` (so "then" is true)."""
        prev = [self.outcomes[j].step for j in self.clauses[k - 1] if j >= 0]
        now = [self.outcomes[j].step for j in self.clauses[k] if j >= 0]
        return min(now) > max(prev)

    def causal(self, k: int) -> bool:
        """Whether clause ``k`` may be joined by a causal word: its outcome's cause is evidenced
        and stated by clause ``k - 1``."""
        o = self.outcome(k)
        return o.evidenced and o.cause in self.clauses[k - 1]

    def state(self, k: int) -> None:
        """Record the facts of clause ``k``'s outcomes (names decided by now)."""
        for j in self.clauses[k]:
            if j >= 0:
                self.facts.add(outcome_fact(self.outcomes[j], self.refs.canon))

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

    def place(self, lang: str) -> str:
        """The destination as a place ({p}), with its board on a shelf (fact recorded)."""
        dest = get_destination(self.dest)
        name = display_name(self.dest, lang)
        target = self.refs.canon(TARGET_ID)
        if len(dest.boards) > 1 and self.rng.random() < 0.7:
            code = "upper" if self.board == len(dest.boards) - 1 else "lower"
            self.facts.add(f"place({target},{self.dest}:{code})")
            board = self.pick((words.EN_BOARD if lang == "en" else words.JA_BOARD)[code])
            return self.pick(words.EN_PLACE_BOARD if lang == "en" else words.JA_PLACE_BOARD).format(b=board, d=name)
        self.facts.add(f"place({target},{self.dest})")
        return name


def split_fact(fact: str) -> tuple[str, list[str]]:
    """A canonical fact as (kind, arguments): ``"hit(plastic_bottle,apple@left)"`` ->
    ``("hit", ["plastic_bottle", "apple@left"])``; a malformed fact has no arguments."""
    kind, _, rest = fact.partition("(")
    if not rest.endswith(")"):
        return fact, []
    return kind, rest[:-1].split(",")


def outcome_fact(o: Outcome, canon: Callable[[int], str]) -> str:
    """The canonical fact of one outcome, with instances named by ``canon``."""
    if o.kind in STATES:
        return f"{o.kind}({canon(o.subject)})"
    return f"{o.kind}({canon(o.subject)},{canon(o.object)})"


# ---- English ----------------------------------------------------------------------------------


def _en_vp(c: _Ctx, k: int, obj: str | None = None) -> str:
    """The bare verb phrase of clause ``k`` with its degree; ``obj`` replaces the object's phrase."""
    i, fused = c.clauses[k]
    o = c.outcomes[i]
    d = display_name(c.dest, "en")
    if o.kind in STATES:
        return c.say(EN_STATE_FORMS(o)).format(d=d)
    strength = c.degree(k)
    obj = obj or c.refs(o.object)  # named before the degree fact, which uses its name
    if fused >= 0:
        template = c.say(words.EN_FUSED[c.outcomes[fused].kind])
    elif o.kind == "lands_on":
        template = c.say(words.EN_LAND)
    elif strength is not None and c.rng.random() < 0.5:  # a verb that says the degree itself
        c.degree_fact(k, strength)
        template = c.say(words.EN_HIT_HARD if strength == "hard" else words.EN_HIT_LIGHT)
        return template.format(o=obj, d=d)
    else:
        template = c.say(words.EN_HIT)
    vp = template.format(o=obj, d=d)
    if strength is not None:
        c.degree_fact(k, strength)
        pre, post = ((words.EN_HARD_PRE, words.EN_HARD_POST) if strength == "hard"
                     else (words.EN_LIGHT_PRE, words.EN_LIGHT_POST))
        vp = f"{c.say(pre)} {vp}" if c.rng.random() < 0.5 else vp + c.say(post)
    return vp


def EN_STATE_FORMS(o: Outcome) -> tuple[str, ...]:  # noqa: N802 - a table lookup read like the other tables
    """English verb phrases for a change of state; the agentless passives only when evidenced."""
    return words.EN_STATE[o.kind] + (words.EN_STATE_CAUSED[o.kind] if o.evidenced else ())


def _en_head(c: _Ctx) -> tuple[str, int, int, bool]:
    """The first clause in a random frame: (text, grammatical subject, last object, whether a
    "which" / object pronoun may follow)."""
    o = c.outcome(0)
    i, fused = c.clauses[0]
    frames = ["plain"] * 9 + ["when"] + (["passive"] if o.kind == "hit" else [])
    frame = c.pick(frames)
    approach = get_destination(c.dest).approach
    if frame == "passive":
        head = c.refs(o.object)
        forms = words.EN_FUSED_PASSIVE[c.outcomes[fused].kind] if fused >= 0 else words.EN_PASSIVE_HIT
        text = f"{head} will " + c.say(forms).format(a=c.refs(o.subject), d=display_name(c.dest, "en"))
        c.state(0)
        return text, o.object, -1, False
    if frame == "when":
        opening = c.say(words.EN_WHEN[approach]).format(t=c.refs(TARGET_ID, words.EN_TARGET_OBJ), p=c.place("en"))
        who = "it" if o.subject == TARGET_ID else c.refs(o.subject)
        text = f"{opening}, {who} will {_en_vp(c, 0)}"
        c.state(0)
        return text, o.subject, o.object, True
    text = f"{c.refs(o.subject)} will {_en_vp(c, 0)}"
    c.state(0)
    if o.subject == TARGET_ID and c.rng.random() < TAIL_P:
        text += c.say(words.EN_TAIL[approach]).format(p=c.place("en"))
        return text, o.subject, o.object, False
    return text, o.subject, o.object, True


def _en_join(c: _Ctx, k: int, subject: int, last: int, which_ok: bool) -> tuple[str, bool]:
    """Clause ``k`` joined to the sentence so far; returns the text and whether "which" may follow."""
    o = c.outcome(k)
    later, causal = c.later(k) and not c.then_said, c.causal(k)
    # "X will knock Y over and fall" leaves open who falls: a change of state after a
    # fused clause (whose object changed state) is said of its subject by name.
    # One bare " and " a sentence: "X will hit Y and fall and hit Z" reads as a list.
    if o.subject == subject and not c.and_said and not (o.kind in STATES and c.clauses[k - 1][1] >= 0):
        c.and_said = True
        pronoun = "it" if which_ok and o.object >= 0 and o.object == last else None
        joiner = c.pick((" and ", " and then ") if later else (" and ",))
        c.then_said |= joiner == " and then "
        vp = _en_vp(c, k, obj=pronoun)
        c.state(k)
        return joiner + vp, which_ok
    options = list(words.EN_NEUTRAL_JOINERS) + (list(words.EN_SEQUENCE_JOINERS) if later else [])
    if o.subject == last and which_ok:
        options += [", which will {vp}"] + ([", which will then {vp}"] if later else [])
    if causal:
        options += words.EN_CAUSAL_JOINERS
        if o.subject == last and which_ok:
            options += [", causing it to {vp}"]
    template = c.pick(options)
    c.then_said |= template in words.EN_SEQUENCE_JOINERS or template == ", which will then {vp}"
    np_ = c.refs(o.subject) if "{np}" in template else ""
    text = template.format(np=np_, vp=_en_vp(c, k))
    c.state(k)
    return text, True


def _english(c: _Ctx) -> str:
    text, subject, last, which_ok = _en_head(c)
    for k in range(1, len(c.clauses)):
        joined, which_ok = _en_join(c, k, subject, last, which_ok)
        text += joined
        subject, last = c.outcome(k).subject, c.outcome(k).object
    return text


def _en_safe(c: _Ctx, untouched: list[int]) -> str:
    """No contact; maybe an obstacle left untouched; then what becomes of the target itself."""
    approach = get_destination(c.dest).approach
    template = c.say(words.EN_SAFE[approach])
    # "{t} will be placed ..." with "the bottle being placed" would say it twice: plain forms there.
    forms = words.EN_TARGET_OBJ if "{r}" in template or "{t} will be" in template else words.EN_TARGET
    t = c.refs(TARGET_ID, forms)
    text = template.format(t=t, r=t, p=c.place("en"))
    c.facts.add(f"safe({c.refs.canon(TARGET_ID)})")
    if untouched and c.rng.random() < 0.5:
        j = c.pick(untouched)
        text += "," + c.say(words.EN_CLEAR).format(o=c.refs(j))
        c.facts.add(f"clear({c.refs.canon(TARGET_ID)},{c.refs.canon(j)})")
    for k in range(len(c.clauses)):
        s = (c.refs(TARGET_ID) if "{r}" in template else "it") if k == 0 else ""
        vp = _en_vp(c, k)
        text += c.say(words.EN_SAFE_THEN).format(s=s, vp=vp) if k == 0 else f" and {vp}"
        c.state(k)
    return text


# ---- Japanese ---------------------------------------------------------------------------------


def _ja_pred(c: _Ctx, k: int) -> tuple[str, str, str]:
    """(complement with the object named and the degree, verb, class) of clause ``k``."""
    i, fused = c.clauses[k]
    o = c.outcomes[i]
    d = display_name(c.dest, "ja")
    if o.kind in STATES:
        forms: tuple[JaVerb, ...] = words.JA_STATE[o.kind] + (words.JA_STATE_CAUSED[o.kind] if o.evidenced else ())
        comp, verb, cls = c.say(forms)
        return comp.format(d=d), verb, cls
    strength = c.degree(k)
    obj = c.refs(o.object)  # named before the degree fact, which uses its name
    adverb = ""
    if fused >= 0:
        forms = words.JA_FUSED[c.outcomes[fused].kind]
    elif o.kind == "lands_on":
        forms = words.JA_LAND
    elif strength is not None and c.rng.random() < 0.5:
        forms = words.JA_HIT_HARD if strength == "hard" else words.JA_HIT_LIGHT
    else:
        forms = words.JA_HIT
        if strength is not None:
            adverb = c.say(words.JA_HARD if strength == "hard" else words.JA_LIGHT)
    if fused >= 0 and strength is not None:
        adverb = c.say(words.JA_HARD if strength == "hard" else words.JA_LIGHT)
    if strength is not None:
        c.degree_fact(k, strength)
    comp, verb, cls = c.say(forms)
    return comp.format(o=obj, d=d) + adverb, verb, cls


def _ja_link(c: _Ctx, k: int, verb: str, cls: str) -> str:
    """The previous verb in a connective form leading into clause ``k``."""
    renyou, te = conjugate(verb, cls)
    options = list(words.JA_NEUTRAL_LINKS)
    if c.later(k):
        options += words.JA_SEQUENCE_LINKS
    if c.causal(k):
        options += words.JA_CAUSAL_LINKS
    return c.pick(options).format(te=te, r=renyou, v=verb)


def _ja_end(c: _Ctx, verb: str, cls: str) -> str:
    endings = words.JA_SHORT_ENDINGS if c.rng.random() < SHORT_ENDING_P else words.JA_LONG_ENDINGS
    return c.say(endings).format(p=verb, m=conjugate(verb, cls)[0] + "ます")


def _japanese(c: _Ctx) -> str:
    o = c.outcome(0)
    frame = c.pick(("plain",) * 9 + ("when",))
    approach = get_destination(c.dest).approach
    if frame == "when":
        text = c.say(words.JA_WHEN[approach]).format(t=c.refs(TARGET_ID, words.JA_TARGET_OBJ), p=c.place("ja"))
        text += "、"
        who = "" if o.subject == TARGET_ID and c.rng.random() < 0.5 else c.refs(o.subject) + "が"
        topic = -1
    else:
        particle = c.pick(("が", "は"))
        who = c.refs(o.subject) + particle
        topic = o.subject if particle == "は" else -1
    comp, verb, cls = _ja_pred(c, 0)
    c.state(0)
    text = (text if frame == "when" else "") + who + comp
    subject = o.subject
    for k in range(1, len(c.clauses)):
        ok = c.outcome(k)
        text += _ja_link(c, k, verb, cls)
        # A subject left unsaid is read as the previous one; a は-topic stays the topic.
        # After a fused clause (its object fell too), a new clause about the subject names it
        # again ("AがBを倒し、Aが転がり"): dropped, it could be read as either.
        drop = ok.subject == subject and (topic < 0 or topic == subject) and c.clauses[k - 1][1] < 0
        who = "" if drop else c.refs(ok.subject) + "が"
        comp, verb, cls = _ja_pred(c, k)
        c.state(k)
        text += who + comp
        subject = ok.subject
    return text + _ja_end(c, verb, cls)


def _ja_safe(c: _Ctx, untouched: list[int]) -> str:
    """No contact; maybe an obstacle left untouched; then what becomes of the target itself."""
    approach = get_destination(c.dest).approach
    target = c.refs.canon(TARGET_ID)
    if untouched and c.rng.random() < 0.5:
        opening, (comp, verb, cls) = c.say(words.JA_CLEAR)
        j = c.pick(untouched)
        t = c.refs(TARGET_ID, words.JA_TARGET if opening.startswith("{t}") else words.JA_TARGET_OBJ)
        text = opening.format(t=t, o=c.refs(j))
        c.facts.add(f"clear({target},{c.refs.canon(j)})")
    else:
        opening, (comp, verb, cls) = c.say(words.JA_SAFE[approach])
        t = c.refs(TARGET_ID, words.JA_TARGET if opening.startswith("{t}") else words.JA_TARGET_OBJ)
        text = opening.format(t=t)
    c.facts.add(f"safe({target})")
    text += comp.format(p=c.place("ja"))
    if c.clauses:
        renyou, te = conjugate(verb, cls)
        text += verb + "が、" if c.rng.random() < 0.3 else c.pick((te + "、", renyou + "、その後、"))
        verb = ""
        text += c.refs(TARGET_ID) + "は"
        for k in range(len(c.clauses)):
            if k:
                text += conjugate(verb, cls)[1] + "、"
            comp, verb, cls = _ja_pred(c, k)
            c.state(k)
            text += comp
    return text + _ja_end(c, verb, cls)


# ---- the public entry points ------------------------------------------------------------------


def _caption(outcomes: list[Outcome], things: Sequence[Thing], destination: str, board: int, lang: str,
             rng: np.random.Generator) -> Caption:
    """One reference: choose what to state, order it, realise it in ``lang``."""
    chosen = _choose(outcomes, rng)
    clauses = _clauses(outcomes, chosen, rng)
    refs = _Refs(things, lang, destination, rng)
    c = _Ctx(outcomes, clauses, refs, destination, board, rng)
    untouched = [t.id for t in things if t.id != TARGET_ID]
    if lang == "en":
        body = _english(c) if is_collision(outcomes) else _en_safe(c, untouched)
        if rng.random() < HEDGE_P:
            body = c.say(words.EN_HEDGE) + body[0].lower() + body[1:]
        text = body[0].upper() + body[1:] + "."
    else:
        body = _japanese(c) if is_collision(outcomes) else _ja_safe(c, untouched)
        if rng.random() < HEDGE_P:
            body = c.say(words.JA_HEDGE) + body
        text = body + "。"
    stated = sorted({i for clause in clauses for i in clause if i >= 0})
    return Caption(lang, text, tuple(stated), tuple(sorted(c.facts | refs.facts)))


def _references(make: Callable[[], Caption], n_refs: int) -> list[Caption]:
    """``n_refs`` captions from ``make``: the first min(3, n_refs) all different, the rest
    different too unless ``EXTRA_DRAWS`` draws find no new text."""
    need, refs = min(3, n_refs), []
    for k in range(n_refs):
        for _ in range(MAX_DRAWS if k < need else EXTRA_DRAWS):
            caption = make()
            if caption.text not in {r.text for r in refs}:
                break
        else:
            if k < need:
                raise RuntimeError("the caption grammar ran out of variants; it has too few synonyms")
        refs.append(caption)
    return refs


def describe(outcomes: list[Outcome], things: Sequence[Thing], destination: str, board: int,
             rng: np.random.Generator, n_refs: int = 5) -> list[Caption]:
    """``n_refs`` English references, then ``n_refs`` Japanese ones, for one episode.

    ``things`` are the target and every obstacle as the head camera sees them
    (`bila_sim.world.view.scene_things`): names, attributes and locators come
    from them. ``board`` is the destination board the target is placed on.
    """
    return [caption for lang in LANGS
            for caption in _references(
                lambda lang=lang: _caption(outcomes, things, destination, board, lang, rng), n_refs)]
