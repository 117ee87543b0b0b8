"""The data card's futures section: how much of each split's outcome the execution noise decides.

From the futures files alone (`bila_sim.data.futures`): the noise model, and per split part
the share of episodes whose rollouts all agree with the nominal one on the collision label,
the primary obstacle, the consequence set and all of these at once (*stable*), and the
distribution of p(collision). An episode that is not stable has a future no predictor can
know from the scene: what it scores against one sampled outcome is partly chance.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from bila_sim.data.summary import DatasetFacts, EpisodeSummary
from bila_sim.episode.futures import FutureFacts, Futures

P_BINS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
"""Edges of the p(collision) histogram's open-interval bins, between the exact 0 and the exact 1."""

_AGREES: dict[str, Callable[[FutureFacts, FutureFacts], bool]] = {
    "collision label": lambda a, b: a.collision == b.collision,
    "primary obstacle": lambda a, b: a.primary == b.primary,
    "consequence set": lambda a, b: a.consequences == b.consequences,
}


def _same(futures: Futures, agrees: Callable[[FutureFacts, FutureFacts], bool]) -> bool:
    nominal = futures.nominal
    return all(agrees(f, nominal) for f in futures.facts)


def _row(name: str, episodes: Sequence[EpisodeSummary]) -> list[object]:
    with_noise = [e.futures for e in episodes if e.futures is not None and e.futures.noisy]
    n = len(with_noise)
    share = (lambda k: f"{k / n:.1%}") if n else (lambda k: "n/a")
    rollouts = np.mean([len(f.noisy) for f in with_noise]) if n else 0.0
    p = [f.p("collision") for f in with_noise]
    return [name, f"{n} of {len(episodes)}", f"{rollouts:.1f}",
            *(share(sum(_same(f, agrees) for f in with_noise)) for agrees in _AGREES.values()),
            share(sum(f.stable for f in with_noise)), f"{np.mean(p):.3f}" if n else "n/a",
            share(sum(0.0 < x < 1.0 for x in p))]


def _histogram(episodes: Sequence[EpisodeSummary]) -> list[tuple[str, int]]:
    """Episodes by p(collision): exactly 0, each bin of `P_BINS` strictly between, exactly 1."""
    p = np.array([e.futures.p("collision") for e in episodes if e.futures is not None and e.futures.noisy])
    inside = p[(p > 0.0) & (p < 1.0)]
    counts = np.histogram(inside, bins=P_BINS)[0]
    names = [f"{'(' if lo == 0.0 else '['}{lo:.1f}, {hi:.1f})" for lo, hi in zip(P_BINS, P_BINS[1:], strict=False)]
    return [("0", int(np.sum(p == 0.0))), *zip(names, counts.tolist(), strict=True), ("1", int(np.sum(p == 1.0)))]


FORESIGHT = (("collision_brier", "collision Brier", 3), ("touched_brier", "touched Brier", 3),
             ("consequence_brier", "consequence Brier", 3), ("expected_obstacle_f1", "E obstacle F1", 1),
             ("expected_consequence_f1", "E consequence F1", 1))
"""The scores of a base-rates file the foresight table shows: key, column, decimals (docs/scores.md)."""


def _foresight(rates: dict, scores: dict, table: Callable[[Sequence[str], list], list[str]]) -> list[str]:
    """Each row of a base-rates file (English) with what it reads and its scores against the rollouts."""
    rows = []
    for name, row in rates["rows"].items():
        values = scores["en"].get(name, {})
        rows.append([name, row["inputs"], *(f"{values[key]:.{digits}f}" if values.get(key) is not None else "n/a"
                                            for key, _, digits in FORESIGHT)])
    return table(("row", "reads", *(column for _, column, _ in FORESIGHT)), rows)


def _knowable(rates: dict, table: Callable[[Sequence[str], list], list[str]]) -> list[str]:
    """The ceiling beside every base rate on caption/test and on its hard split (from the base-rates file)."""
    hard, futures = rates["hard"], rates["futures"]
    reasons = ", ".join(f"{why} {n}" for why, n in hard["reasons"].items())
    return ["", f"What is knowable on `caption/test` (`bila-model base-rates`, [docs/scores.md](../docs/scores.md)): "
            f"{futures['episodes']} of its episodes have noisy rollouts ({futures['rollouts']} in all), "
            f"{futures['stable']} of them stable. Every score is an expectation over the rollouts (Brier: lower is "
            "better; E ... F1: the expected F1 of the row's caption, %); *ceiling* predicts each rollout from the "
            "others (leave one out):", "", *_foresight(rates, rates["scores"], table), "",
            f"The hard split: the {hard['size']} test episodes ({hard['collisions']} colliding) where the placement "
            f"mode, the overlap rule or the swept-volume rule gets the nominal outcome wrong, or 0.2 <= "
            f"p(collision) <= 0.8 (by reason: {reasons}). On it alone:", "",
            *_foresight(rates, hard["scores"], table)]


def futures_section(facts: DatasetFacts, table: Callable[[Sequence[str], list], list[str]],
                    rates: dict | None = None) -> list[str]:
    """The card's ``## Futures`` section (``table`` is the card's Markdown table writer): the validation and
    test parts (training episodes get no rollouts by default), and with ``rates`` (the base-rates file of
    caption/test) the ceiling, the base rates against the rollouts and the hard split."""
    options = facts.manifest["config"].get("futures", {})
    lines = ["## Futures", "",
             f"Each episode's plan executed again under the execution noise (`bila-sim futures`, "
             f"[docs/futures.md](../docs/futures.md)): the placement moved by Gaussian noise of "
             f"{options.get('position_sd', 0) * 1000:g} mm along each horizontal axis and "
             f"{options.get('yaw_sd', 0):g} degrees about the vertical, the release height by "
             f"{options.get('release_sd', 0) * 1000:g} mm; {options.get('rollouts')} noisy rollouts for the "
             f"episodes of `cam/val` and `cam/test`, {options.get('other_rollouts')} for the other splits' "
             f"validation and test parts, {options.get('train_rollouts')} for the rest. An episode is *stable* "
             "when every rollout agrees with the nominal one on all three facts.", ""]
    by_index = {e.index: e for e in facts.episodes}
    if not any(e.futures is not None for e in facts.episodes):
        return [*lines, "None yet: run `bila-sim futures DIR`."]
    rows = []
    for name, parts in facts.splits.items():
        for part in ("val", "test"):
            episodes = [by_index[k] for k in parts[part]]
            if any(e.futures is not None for e in episodes):
                rows.append(_row(f"{name}/{part}", episodes))
    lines += table(("split", "episodes with futures", "noisy rollouts (mean)",
                    *(f"{what} the same in every rollout" for what in _AGREES), "stable", "mean p(collision)",
                    "0 < p(collision) < 1"), rows)
    test = [by_index[k] for k in facts.splits["cam"]["test"]]
    lines += ["", "p(collision) over the noisy rollouts of `cam/test`'s episodes:", "",
              *table(("p(collision)", "episodes"), _histogram(test))]
    return lines + (_knowable(rates, table) if rates is not None else [])
