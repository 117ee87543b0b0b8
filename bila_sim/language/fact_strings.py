"""Caption facts as strings: how a fact is written, and split back into its parts.

The canonical fact format (listed in `bila_sim.language.grammar`'s docstring) is what the grammar
writes, each language's parser recovers from the text, `bila_sim.language.truth` checks and
`bila_sim.data.independent` checks again with its own definitions: all of them read and write it
through these functions, which know nothing of geometry or words.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from bila_sim.facts import STATES, Outcome

ORDER_WORDS = ("then", "so")
"""Kinds of the facts a joiner word states (`order_fact`): a sequence word, a causal one."""
BAND_WORD = "band"
"""Kind of the fact a hedge states (`band_fact`)."""


def locator_fact(name: str, code: str) -> str:
    """The fact a locator states about an instance of ``name`` (see the module docstring)."""
    if ":" in code:
        rel, others = code.split(":")
        return f"{rel}({name},{others.replace('+', ',')})"
    if code == "edge":
        return f"edge({name})"
    if code in ("upper", "lower"):
        return f"board({name},{code})"
    return f"ref({name},{code})"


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


def order_fact(word: str, outcomes: Sequence[Outcome], p: int, q: int, canon: Callable[[int], str]) -> str:
    """``then(P;Q)`` (Q is said to happen after P) or ``so(P;Q)`` (P is said to cause Q), P and Q the
    outcome facts of outcomes ``p`` and ``q``: what a sequence or causal word claims."""
    return f"{word}({outcome_fact(outcomes[p], canon)};{outcome_fact(outcomes[q], canon)})"


def split_order_fact(fact: str) -> tuple[str, str, str] | None:
    """An order fact as (word, P, Q); None for any other fact."""
    word, _, rest = fact.partition("(")
    if word not in ORDER_WORDS or not rest.endswith(")") or rest.count(";") != 1:
        return None
    p, q = rest[:-1].split(";")
    return word, p, q


def band_fact(band: str, fact: str) -> str:
    """``band(B;F)``: the caption says fact ``F`` (an outcome, ``safe`` or ``clear`` fact) with the
    hedge of band ``B`` (``likely``, ``possible``: `bila_sim.language.bands`). A fact said without a
    hedge in a caption written from a likelihood has none: it is said as certain."""
    return f"{BAND_WORD}({band};{fact})"


def split_band_fact(fact: str) -> tuple[str, str] | None:
    """A band fact as (band, F); None for any other fact."""
    word, _, rest = fact.partition("(")
    if word != BAND_WORD or not rest.endswith(")") or ";" not in rest:
        return None
    band, _, inner = rest[:-1].partition(";")
    return band, inner
