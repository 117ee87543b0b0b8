"""Probability bands: how sure a caption that describes a future under execution noise says it is.

A caption written with a *likelihood* (the probabilities a future's noisy rollouts give,
`bila_sim.episode.futures.Futures.probabilities`) states each nominal outcome with the band its
probability falls in, so that a hedge means something: ``certain`` ("will", でしょう) at
p >= 0.9, ``likely`` ("will probably", おそらく…でしょう) from 0.6, ``possible`` ("might",
かもしれません) from 0.3; below 0.3 the outcome is left unsaid, and with it whatever it
caused. The band of a stated fact is itself a fact (``band(likely;tips_over(cup))``, written by
`bila_sim.language.fact_strings.band_fact`); a stated outcome without one is certain. Without a
likelihood (the nominal captions, which describe the one stored rollout) nothing is hedged.

What each fact's probability is, in the likelihood's keys ((kind, subject, object) as the
futures store them):

* S hitting or knocking O: p(``hit`` or ``knocks``, S, O), that S itself touches O;
* the target landing on O: p(``lands_on``, target, O);
* a change of state of X: p(kind, X, -1);
* a safe placement: 1 - p(``collision``, -1, -1); O left untouched: 1 - p(``touched``, O, -1).

A consequence the rollouts make at least possible that the stored outcomes lack (the stored
rollout was the unlikely one) is told too, with its band (`missing_consequences`).

docs/truth.md sets these beside the independent check's own (`bila_sim.data.independent`).
"""

from __future__ import annotations

from collections.abc import Mapping

from bila_sim.errors import ConfigError
from bila_sim.facts import STATES, Outcome

BANDS = (("certain", 0.9), ("likely", 0.6), ("possible", 0.3))
"""Each band and the least probability it is said from, most sure first; below the last, unsaid."""
CERTAIN, LIKELY, POSSIBLE = (name for name, _ in BANDS)
HEDGED = (LIKELY, POSSIBLE)
"""The bands a caption marks with a hedge word (and records as a ``band`` fact)."""
TOLERANCE = 1e-9
"""A probability this close below a band's limit is in the band (k/n is not always exact in floats)."""

Likelihood = Mapping[tuple[str, int, int], float]
"""(kind, subject, object) -> probability over a future's noisy rollouts; absent keys are 0."""
COLLISION = ("collision", -1, -1)
CONSEQUENCE_KINDS = (*STATES, "lands_on")
"""The outcome kinds a likelihood gives whole (kind, subject and object): what `missing_consequences` tells."""


def band_of(p: float) -> str | None:
    """The band probability ``p`` is said in, or None below the last band (unsaid)."""
    return next((name for name, low in BANDS if p >= low - TOLERANCE), None)


def band_range(band: str) -> tuple[float, float]:
    """[low, high) of a band's probabilities (high 1 + a tolerance for ``certain``)."""
    limits = [low for _, low in BANDS]
    names = [name for name, _ in BANDS]
    if band not in names:
        raise ConfigError(f"unknown band {band!r}: one of {', '.join(names)}")
    k = names.index(band)
    return limits[k], (limits[k - 1] if k else 1.0 + TOLERANCE)


def in_band(p: float, band: str) -> bool:
    """Whether probability ``p`` is in ``band`` (`band_of` gives it); `ConfigError` for an unknown band."""
    band_range(band)  # refuses an unknown band
    return band_of(p) == band


def check_likelihood(likelihood: Likelihood) -> None:
    """Refuse a likelihood a caption cannot be hedged by: one without p(collision) (a future with no
    noisy rollout has none: describe it with ``likelihood=None``), or a probability outside [0, 1]."""
    if COLLISION not in likelihood:
        raise ConfigError("the likelihood has no p(collision): it comes from no noisy rollout; "
                          "describe the episode with likelihood=None")
    bad = [key for key, p in likelihood.items() if not 0.0 <= p <= 1.0]
    if bad:
        raise ConfigError(f"the likelihood of {bad[0]} is {likelihood[bad[0]]}, not a probability; "
                          "pass the future's probabilities (Futures.probabilities)")


def outcome_key(kind: str, subject: int, obj: int) -> tuple[str, int, int]:
    """The likelihood key of an outcome of ``kind`` (see the module docstring)."""
    if kind in ("hit", "knocks", "lands_on"):
        return kind, subject, obj
    if kind in STATES:
        return kind, subject, -1
    raise ConfigError(f"no probability of an outcome of kind {kind!r}: hit, knocks, {', '.join(CONSEQUENCE_KINDS)}")


def outcome_probability(o: Outcome, likelihood: Likelihood) -> float:
    """How likely outcome ``o`` is (its key's probability)."""
    return likelihood.get(outcome_key(o.kind, o.subject, o.object), 0.0)


def safe_probability(likelihood: Likelihood) -> float:
    """How likely the placement touches no obstacle."""
    return 1.0 - likelihood.get(COLLISION, 0.0)


def clear_probability(obstacle: int, likelihood: Likelihood) -> float:
    """How likely nothing touches ``obstacle``."""
    return 1.0 - likelihood.get(("touched", obstacle, -1), 0.0)


def outcome_bands(outcomes: list[Outcome], likelihood: Likelihood | None) -> list[str | None]:
    """Each outcome's band; an outcome caused (through any chain) by an unsaid one is unsaid too,
    so that no clause is told without the cause it follows from. All certain without a likelihood."""
    if likelihood is None:
        return [CERTAIN] * len(outcomes)
    own = [band_of(outcome_probability(o, likelihood)) for o in outcomes]

    def said(i: int, seen: frozenset[int] = frozenset()) -> bool:
        if own[i] is None:
            return False
        cause = outcomes[i].cause
        return not 0 <= cause < len(outcomes) or cause in seen or said(cause, seen | {i})

    return [own[i] if said(i) else None for i in range(len(outcomes))]



def missing_consequences(outcomes: list[Outcome], likelihood: Likelihood,
                         instances: set[int]) -> list[tuple[Outcome, str]]:
    """The consequences of the ``instances`` that are at least possible but that the stored outcomes
    lack, each as an outcome to tell (no cause and step -1: no sequence or causal word leads to it)
    with its band, most likely first."""
    stored = {outcome_key(o.kind, o.subject, o.object) for o in outcomes if o.kind in CONSEQUENCE_KINDS}
    found = []
    for (kind, subject, obj), p in sorted(likelihood.items(), key=lambda item: (-item[1], item[0])):
        band = band_of(p)
        if (band is None or kind not in CONSEQUENCE_KINDS or (kind, subject, obj) in stored
                or subject not in instances or (kind == "lands_on" and obj not in instances)):
            continue
        found.append((Outcome(kind, subject, obj if kind == "lands_on" else -1, -1, -1), band))
    return found
