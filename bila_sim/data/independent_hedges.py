"""The independent check of hedged captions: every band measured again from the stored rollouts.

A caption written from a future's likelihood (`bila_sim.language.grammar.describe` with
``likelihood=``) says each outcome with a band (``band(likely;F)``; an outcome, ``safe`` or
``clear`` fact without one is said as certain). The grammar bands a fact by the probabilities
the futures store (`bila_sim.episode.futures.Futures.probabilities`: p(hit, S, O) for S hitting
O); this module counts again, from the rollouts' stored outcome lists and with its own reading
of each fact, in how many of an episode's noisy rollouts (those whose physics was accepted) the
fact holds, and puts the share in its own statement of the bands (`BANDS`). It imports none of
`bila_sim.language.bands`, `truth`, `relations` or `parse`; names are denoted by the
independent check's own geometry (`bila_sim.data.independent.Episode.denote`). docs/truth.md
sets both side by side.

What holds in a rollout:

* ``hit(S,O)``, ``knocks(S,O)``: an outcome of that kind by a denoted S on a denoted O; the
  interaction must also be a stored outcome (as for every caption: a hedged caption tells only
  the stored interactions);
* ``lands_on(T,O)``, ``tips_over(X)`` ...: an outcome of that kind (and subject, and object); it
  need not be stored (a hedged caption also tells what the stored rollout missed);
* ``safe(T)``: no hit and no lands_on outcome; ``clear(T,O)``: no hit, knocks or lands_on of O.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

from tqdm import tqdm

from bila_sim.data.independent import FALSE, TRUE, Episode, Judged, Report, best, worst
from bila_sim.data.shards import DatasetDir, EpisodeRecord, ShardReader
from bila_sim.facts import INTERACTIONS, STATES, Outcome
from bila_sim.language.fact_strings import split_band_fact, split_fact

BANDS = (("certain", 0.9), ("likely", 0.6), ("possible", 0.3))
"""The declared bands (the issue's): each from its probability up to the next one's, certain to 1."""
HEDGED_KINDS = (*INTERACTIONS, *STATES, "safe", "clear")
"""Fact kinds a hedged caption says with a band (certain when it has no band fact)."""
_STORED_TOO = ("hit", "knocks", "safe", "clear")
"""Banded kinds whose plain fact must hold of the stored episode too (a caption tells only stored interactions)."""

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

    def _choices(self, kind: str, args: list[str]) -> list[tuple[Holds, Judged]]:
        """For each choice of denoted instances: whether the fact holds in a rollout, and how true the
        naming is."""
        if kind in STATES and len(args) == 1:
            return [(lambda oc, s=s: any(o.kind == kind and o.subject == s for o in oc), d)
                    for s, d in self.denote(args[0]).items()]
        if kind in INTERACTIONS and len(args) == 2:
            pairs = [(s, o, worst(ds, do)) for s, ds in self.denote(args[0]).items()
                     for o, do in self.denote(args[1]).items()]
            return [(lambda oc, s=s, t=t: any(o.kind == kind and o.subject == s and o.object == t for o in oc), d)
                    for s, t, d in pairs]
        if kind == "safe" and len(args) == 1:
            return [(lambda oc: not any(o.kind in ("hit", "lands_on") for o in oc), self.denoted(args[0]))]
        if kind == "clear" and len(args) == 2:
            return [(lambda oc, t=t: not any(o.kind in INTERACTIONS and o.object == t for o in oc), d)
                    for t, d in self.denote(args[1]).items()]
        return []

    def banded(self, said: str, fact: str) -> Judged:
        """How true it is that ``fact`` has band ``said`` over the rollouts: true when the share of
        rollouts where it holds is in the band; false otherwise, or without rollouts."""
        if not self.samples:
            return Judged(FALSE, "no noisy rollouts stored")
        if said not in {name for name, _ in BANDS}:
            return Judged(FALSE, f"unknown band {said!r}")
        judged = []
        for holds, naming in self._choices(*split_fact(fact)):
            strict = self._share(holds, said, naming)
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


def independent_check(data_dir: str | Path, examples: int = 3, progress: bool = True) -> Report:
    """Check every caption of the dataset in ``data_dir`` with the checker's own definitions: each episode's
    stored captions (`Episode`) and, where it has futures, its hedged references (`HedgedEpisode`)."""
    data = DatasetDir(data_dir)
    report = Report(data.path, examples)
    with tqdm(total=data.manifest["episodes"], unit="episode", desc="independent check", disable=not progress) as bar:
        for shard in data.manifest["shards"]:
            futures = data.futures_reader(shard["file"])
            with ShardReader(data.path / shard["file"]) as reader:
                for row in range(len(reader)):
                    record = reader.record(row)
                    future = futures.episode(row) if futures is not None else None
                    if future is None or not future.captions:
                        report.add(Episode(record))
                    else:
                        episode = HedgedEpisode(dataclasses.replace(record, futures=future))
                        report.add(episode)
                        add_hedged(report, episode, future.captions)
                    bar.update()
            if futures is not None:
                futures.close()
    return report
