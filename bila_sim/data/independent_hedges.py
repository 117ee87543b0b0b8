"""The independent check of hedged captions: every band measured again from the stored rollouts.

A caption written from a future's likelihood (`bila_sim.language.grammar.describe` with
``likelihood=``) says each outcome with a band (``band(likely;F)``; an outcome, ``safe`` or
``clear`` fact without one is said as certain). The grammar bands a fact by the probabilities
the futures store (`bila_sim.episode.futures.Futures.probabilities`: p(touched O) for any hit of
O); this module counts again, from the rollouts' stored outcome lists and with its own reading
of each fact, in how many of an episode's noisy rollouts (those whose physics was accepted) the
fact holds, and puts the share in its own statement of the bands (`BANDS`). It imports none of
`bila_sim.language.bands`, `truth`, `relations` or `parse`; names are denoted by the
independent check's own geometry (`bila_sim.data.independent.Episode.denote`). docs/truth.md
sets both side by side.

What holds in a rollout:

* ``hit(S,O)``, ``knocks(S,O)``: an outcome of that kind by a denoted S on a denoted O. The
  grammar's band is that of O being touched by anything, so a band right only for that (the hand
  is said to hit the cup, the target touches it too) is *doubtful*; the interaction must also be
  a stored outcome (as for every caption), since the rollouts cannot say who touched O;
* ``lands_on(T,O)``, ``tips_over(X)`` ...: an outcome of that kind (and subject, and object); it
  need not be stored (a hedged caption also tells what the stored rollout missed);
* ``safe(T)``: no hit and no lands_on outcome; ``clear(T,O)``: no hit, knocks or lands_on of O.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from bila_sim.data.independent import DOUBTFUL, FALSE, TRUE, Episode, Judged, Report, best, worst
from bila_sim.data.shards import EpisodeRecord
from bila_sim.facts import INTERACTIONS, STATES, Outcome
from bila_sim.language.fact_strings import split_band_fact, split_fact

BANDS = (("certain", 0.9), ("likely", 0.6), ("possible", 0.3))
"""The declared bands (the issue's): each from its probability up to the next one's, certain to 1."""
HEDGED_KINDS = (*INTERACTIONS, *STATES, "safe", "clear")
"""Fact kinds a hedged caption says with a band (certain when it has no band fact)."""
_STORED_TOO = ("hit", "knocks", "safe", "clear")
"""Banded kinds whose plain fact must hold of the stored episode too (the rollouts cannot say who touched)."""

Holds = Callable[[tuple[Outcome, ...]], bool]


def band(share: float) -> str | None:
    """The band a share of rollouts falls in (None: below the last, unsaid); 1e-9 of float slack."""
    return next((name for name, low in BANDS if share >= low - 1e-9), None)


def noisy_outcomes(record: EpisodeRecord) -> list[tuple[Outcome, ...]]:
    """The outcome lists of the episode's noisy rollouts whose physics was accepted (none without futures)."""
    futures = record.futures
    return [] if futures is None else [r.outcomes for r in futures.rollouts if r.index > 0 and r.status == "ok"]


class HedgedEpisode(Episode):
    """One stored episode with its rollouts, its hedged captions' bands judged against them."""

    def __init__(self, record: EpisodeRecord) -> None:
        super().__init__(record)
        self.samples = noisy_outcomes(record)

    def _share(self, holds: Holds, said: str, naming: Judged) -> Judged:
        """How true band ``said`` is of the rollouts where ``holds``, with the naming's verdict."""
        k, n = sum(map(holds, self.samples)), len(self.samples)
        measured = f"{k} of {n} rollouts ({band(k / n) or 'unsaid'})"
        return worst(Judged(TRUE if band(k / n) == said else FALSE, measured), naming)

    def _choices(self, kind: str, args: list[str]) -> list[tuple[Holds, Holds | None, Judged]]:
        """For each choice of denoted instances: (whether the fact holds in a rollout, the grammar's
        looser reading of a hit or knock, how true the naming is)."""
        if kind in STATES and len(args) == 1:
            return [(lambda oc, s=s: any(o.kind == kind and o.subject == s for o in oc), None, d)
                    for s, d in self.denote(args[0]).items()]
        if kind in INTERACTIONS and len(args) == 2:
            pairs = [(s, o, worst(ds, do)) for s, ds in self.denote(args[0]).items()
                     for o, do in self.denote(args[1]).items()]
            return [(lambda oc, s=s, t=t: any(o.kind == kind and o.subject == s and o.object == t for o in oc),
                     None if kind == "lands_on" else (lambda oc, t=t: any(
                         o.kind in INTERACTIONS and o.object == t for o in oc)), d) for s, t, d in pairs]
        if kind == "safe" and len(args) == 1:
            return [(lambda oc: not any(o.kind in ("hit", "lands_on") for o in oc), None, self.denoted(args[0]))]
        if kind == "clear" and len(args) == 2:
            return [(lambda oc, t=t: not any(o.kind in INTERACTIONS and o.object == t for o in oc), None, d)
                    for t, d in self.denote(args[1]).items()]
        return []

    def banded(self, said: str, fact: str) -> Judged:
        """How true it is that ``fact`` has band ``said`` over the rollouts: true when the share of
        rollouts where it holds is in the band; doubtful when only the grammar's reading of a hit or
        knock (its object touched by anything) is; false otherwise, or without rollouts."""
        if not self.samples:
            return Judged(FALSE, "no noisy rollouts stored")
        if said not in {name for name, _ in BANDS}:
            return Judged(FALSE, f"unknown band {said!r}")
        judged = []
        for holds, loose, naming in self._choices(*split_fact(fact)):
            strict = self._share(holds, said, naming)
            if strict.verdict == FALSE and loose is not None and self._share(loose, said, naming).verdict == TRUE:
                strict = Judged(DOUBTFUL, f"{strict.measured}, but its object is touched in the band")
            judged.append(strict)
        return best(judged, f"{fact} names nothing in the scene")

    def check_hedged(self, facts: Sequence[str]) -> dict[str, Judged | None]:
        """The verdict of every fact of one hedged caption: a band fact by `banded` (its fact must be
        said too); a fact of a banded kind by `banded` with its band (certain without a band fact),
        a hit, knock, safe or clear fact also against the stored episode (`Episode.check`); every
        other fact as `Episode.check` judges it."""
        bands = {split[1]: split[0] for f in facts if (split := split_band_fact(f)) is not None}
        out: dict[str, Judged | None] = {}
        for fact in facts:
            split, kind = split_band_fact(fact), split_fact(fact)[0]
            if split is not None:
                out[fact] = self.banded(*split) if split[1] in facts else Judged(FALSE, "its fact is not said")
            elif kind in HEDGED_KINDS:
                stored = [self.check(fact)] if kind in _STORED_TOO else []
                out[fact] = worst(self.banded(bands.get(fact, "certain"), fact), *stored)
            else:
                out[fact] = self.check(fact)
        return out


def add_hedged(report: Report, episode: HedgedEpisode, captions: Sequence) -> None:
    """Count the verdicts of the hedged ``captions`` (each with ``lang``, ``text``, ``facts``) of
    ``episode`` into ``report`` (kind ``band`` for the band facts)."""
    for caption in captions:
        report.tally(episode.record.index, caption.lang, caption.text, episode.check_hedged(caption.facts))
