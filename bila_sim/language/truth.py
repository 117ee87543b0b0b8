"""Whether the facts a caption states are true of its episode.

A caption's ``facts`` (`bila_sim.language.grammar`) are read back from its text
by `bila_sim.language.parse.caption_facts`; this module closes the loop by
checking each fact against what the simulation recorded: the outcomes, the
head camera's `Thing`s, the catalogue, the destination and the board. So a
stored caption is verifiably true without trusting the grammar that wrote it:
`bila-sim validate` runs `false_facts` on every caption.

An object in a fact is a catalogue name (``hand`` / ``forearm`` for the robot)
with an optional locator (``apple@left``); it denotes every instance of that
name the locator is true of. Order words ("the other apple", codes ``first``,
``other``, ``second``...) say which was mentioned first, not where it is, so
they denote every instance of the type. A fact is true when some choice of the
denoted instances makes it true.

A caption written from a likelihood (`bila_sim.language.bands`) is checked with that
likelihood: each ``band(B;F)`` fact against the probability of F, and each outcome, ``safe``
or ``clear`` fact said without one as certain (p >= 0.9). What the likelihood measures of an
outcome is checked against it alone: a change of state of X and the target landing on O need
not be in the stored outcomes; a hit or knock of O by S must be one (a caption tells only the
stored interactions), with its p(hit or knocks, S, O) in the band.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from bila_sim.facts import (
    FOREARM_ID,
    HAND_ID,
    INTERACTIONS,
    STATES,
    Outcome,
    Thing,
    is_collision,
    touched_obstacles,
)
from bila_sim.language import relations
from bila_sim.language.bands import (
    CERTAIN,
    Likelihood,
    check_likelihood,
    clear_probability,
    in_band,
    outcome_key,
    safe_probability,
)
from bila_sim.language.fact_strings import split_band_fact, split_fact, split_order_fact
from bila_sim.language.grammar import interaction_strength
from bila_sim.world.catalog import get_destination, get_object

_GEOMETRIC = ("left", "right", "near", "far", "edge", "upper", "lower")
"""Locator codes that say where an instance is (the rest say in which order it was mentioned)."""
_AGENTS = {"hand": HAND_ID, "forearm": FOREARM_ID}


class _Episode:
    """The record a caption is checked against, with the denotation of object tokens."""

    def __init__(self, outcomes: Sequence[Outcome], things: Sequence[Thing], destination: str, board: int) -> None:
        self.outcomes, self.things = list(outcomes), list(things)
        self.destination, self.board = destination, board
        self.boards = len(get_destination(destination).boards)

    def of_type(self, name: str) -> list[Thing]:
        return [t for t in self.things if t.name == name]

    def codes(self, t: Thing) -> set[str]:
        """Every locator code true of ``t``: those that pick it out and those merely true of it."""
        return set(relations.locators(t, self.things, self.boards)) | set(
            relations.modifiers(t, self.things, self.boards))

    def denote(self, token: str) -> set[int]:
        """Instance ids an object token can mean (empty: it names nothing in the scene)."""
        name, _, code = token.partition("@")
        if name in _AGENTS:
            return {_AGENTS[name]} if not code else set()
        things = self.of_type(name)
        if code and (code in _GEOMETRIC or ":" in code):
            things = [t for t in things if code in self.codes(t)]
        elif code and len(things) < 2:
            return set()  # an order word ("the other apple") needs two of a kind
        return {t.id for t in things}

    def thing(self, i: int) -> Thing:
        return next(t for t in self.things if t.id == i)


def _outcome(kind: str) -> Callable[[_Episode, list[str]], bool]:
    def check(e: _Episode, args: list[str]) -> bool:
        subjects = e.denote(args[0])
        objects = e.denote(args[1]) if len(args) > 1 else {-1}
        return any(o.kind == kind and o.subject in subjects and (o.object in objects or kind in STATES)
                   for o in e.outcomes)
    return check


def _catalogue(field: str) -> Callable[[_Episode, list[str]], bool]:
    def check(e: _Episode, args: list[str]) -> bool:
        name = args[0].partition("@")[0]
        return bool(e.denote(args[0])) and getattr(get_object(name), field) == args[1]
    return check


def _size(e: _Episode, args: list[str]) -> bool:
    return any(relations.size_word(e.thing(i), e.things) == args[1] for i in e.denote(args[0]))


def _ref(e: _Episode, args: list[str]) -> bool:
    return bool(e.denote(f"{args[0]}@{args[1]}"))


def _relation(rel: str) -> Callable[[_Episode, list[str]], bool]:
    def check(e: _Episode, args: list[str]) -> bool:
        return bool(e.denote(f"{args[0]}@{rel}:{args[1]}"))
    return check


def _between(e: _Episode, args: list[str]) -> bool:
    return bool(e.denote(f"{args[0]}@between:{args[1]}+{args[2]}"))


def _edge(e: _Episode, args: list[str]) -> bool:
    return bool(e.denote(f"{args[0]}@edge"))


def _board(e: _Episode, args: list[str]) -> bool:
    return bool(e.denote(f"{args[0]}@{args[1]}"))


def _strength(word: str) -> Callable[[_Episode, list[str]], bool]:
    def check(e: _Episode, args: list[str]) -> bool:
        subjects, objects = e.denote(args[0]), e.denote(args[1])
        return any(o.kind in ("hit", "knocks") and o.subject in subjects and o.object in objects
                   and interaction_strength(e.outcomes, i) == word for i, o in enumerate(e.outcomes))
    return check


def _denoted_outcomes(e: _Episode, fact: str) -> list[int]:
    """Indices of the outcomes an outcome fact can mean."""
    kind, args = split_fact(fact)
    if kind not in (*INTERACTIONS, *STATES) or len(args) != (1 if kind in STATES else 2):
        return []
    subjects = e.denote(args[0])
    objects = e.denote(args[1]) if len(args) > 1 else set()
    return [i for i, o in enumerate(e.outcomes)
            if o.kind == kind and o.subject in subjects and (kind in STATES or o.object in objects)]


def _order(e: _Episode, word: str, p: str, q: str) -> bool:
    """``then(P;Q)``: some outcome P means happens before some Q means; ``so(P;Q)``: some Q is caused,
    with evidence, by some P no later than it."""
    ps, qs = _denoted_outcomes(e, p), _denoted_outcomes(e, q)
    if word == "then":
        return any(e.outcomes[j].step > e.outcomes[i].step for i in ps for j in qs)
    return any(e.outcomes[j].cause == i and e.outcomes[j].evidenced and e.outcomes[j].step >= e.outcomes[i].step
               for i in ps for j in qs)


def _place(e: _Episode, args: list[str]) -> bool:
    destination, _, code = args[1].partition(":")
    if destination != e.destination or not e.denote(args[0]):
        return False
    if not code:
        return True
    return code == ("upper" if e.board == e.boards - 1 else "lower" if e.board == 0 else "")


def _safe(e: _Episode, args: list[str]) -> bool:
    return bool(e.denote(args[0])) and not is_collision(e.outcomes)


def _clear(e: _Episode, args: list[str]) -> bool:
    touched = touched_obstacles(e.outcomes)
    return any(i not in touched for i in e.denote(args[1])) and not is_collision(e.outcomes)


_CHECKS: dict[str, tuple[int, Callable[[_Episode, list[str]], bool]]] = {
    **{kind: (2, _outcome(kind)) for kind in INTERACTIONS},
    **{kind: (1, _outcome(kind)) for kind in STATES},
    "colour": (2, _catalogue("colour")), "material": (2, _catalogue("material")), "size": (2, _size),
    "ref": (2, _ref), **{rel: (2, _relation(rel)) for rel in relations.RELATIONAL}, "between": (3, _between),
    "edge": (1, _edge), "board": (2, _board), "hard": (2, _strength("hard")), "light": (2, _strength("light")),
    "place": (2, _place), "safe": (1, _safe), "clear": (2, _clear),
}
"""Fact kind -> (number of arguments, the check)."""


_BANDED = (*INTERACTIONS, *STATES, "safe", "clear")
"""Fact kinds a caption written from a likelihood says with a band."""


def _holds(e: _Episode, fact: str) -> bool:
    """Whether one fact (not a band fact) is true of the stored episode."""
    order = split_order_fact(fact)
    if order is not None:
        return _order(e, *order)
    kind, args = split_fact(fact)
    arity, check = _CHECKS.get(kind, (-1, None))
    try:
        return check is not None and len(args) == arity and check(e, args)
    except (KeyError, StopIteration, ValueError):  # an unknown catalogue name
        return False


def _probabilities(e: _Episode, fact: str, likelihood: Likelihood) -> list[float]:
    """The probabilities a banded fact may have, one per choice of the instances it denotes (a hit or
    knock: of each stored outcome it can mean)."""
    kind, args = split_fact(fact)
    try:
        if kind in ("hit", "knocks"):
            stored = _denoted_outcomes(e, fact)
            return [likelihood.get(outcome_key(kind, e.outcomes[i].subject, e.outcomes[i].object), 0.0)
                    for i in stored]
        if kind == "lands_on" and len(args) == 2:
            return [likelihood.get(outcome_key(kind, s, o), 0.0) for s in e.denote(args[0]) for o in e.denote(args[1])]
        if kind in STATES and len(args) == 1:
            return [likelihood.get(outcome_key(kind, s, -1), 0.0) for s in e.denote(args[0])]
        if kind == "safe" and len(args) == 1 and e.denote(args[0]):
            return [safe_probability(likelihood)]
        if kind == "clear" and len(args) == 2 and e.denote(args[0]):
            return [clear_probability(o, likelihood) for o in e.denote(args[1])]
    except (KeyError, StopIteration, ValueError):  # an unknown catalogue name
        return []
    return []


def _in_band(e: _Episode, fact: str, band: str, likelihood: Likelihood) -> bool:
    """Whether a fact said with ``band`` has a probability in it (and a hit or knock happened)."""
    try:
        return any(in_band(p, band) for p in _probabilities(e, fact, likelihood))
    except ValueError:  # an unknown band
        return False


def false_facts(facts: Sequence[str], outcomes: Sequence[Outcome], things: Sequence[Thing], destination: str,
                board: int, likelihood: Likelihood | None = None) -> list[str]:
    """The facts (of one caption) that the episode does not bear out, in the order given; [] when all hold.

    ``board`` is the placement's board (``placement_surface``). A fact of an
    unknown kind, with the wrong number of arguments, or naming an object the
    scene does not hold, is false. With ``likelihood`` (the caption's, `bila_sim.language.bands`)
    every banded fact is checked against it (see the module docstring); without one a band fact
    is false: a caption of the stored outcomes has no hedge.
    """
    episode = _Episode(outcomes, things, destination, board)
    if likelihood is not None:
        check_likelihood(likelihood)
    hedged = {split[1]: split[0] for f in facts if (split := split_band_fact(f)) is not None}
    bad = []
    for fact in facts:
        split = split_band_fact(fact)
        if split is not None:
            ok = likelihood is not None and split[1] in facts and _in_band(episode, split[1], split[0], likelihood)
        elif likelihood is not None and split_fact(fact)[0] in _BANDED:
            kind = split_fact(fact)[0]
            stored = kind in ("lands_on", *STATES) or _holds(episode, fact)  # what the likelihood cannot tell
            ok = stored and _in_band(episode, fact, hedged.get(fact, CERTAIN), likelihood)
        else:
            ok = _holds(episode, fact)
        if not ok:
            bad.append(fact)
    return bad
