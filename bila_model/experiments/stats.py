"""The table's statistics: mean +- std over seeds, and the full model against every other main row, paired
over test episodes (bootstrap, Wilcoxon signed-rank) and over seeds (paired t-test)."""

from __future__ import annotations

import math

import numpy as np

from bila_model.experiments.table_spec import FULL, GENERALISATION_ROWS, MAIN_ROWS, METRICS, TESTED, Row, TableSpec
from bila_sim.data import Metrics

BOOTSTRAP = 10_000


def paired_bootstrap(a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = BOOTSTRAP
                     ) -> tuple[float, float, float, float]:
    """Mean of a - b, its 95% bootstrap interval, and the one-sided p-value P(mean(a - b) <= 0)."""
    diff = a - b
    means = diff[rng.integers(0, len(diff), (n, len(diff)))].mean(1)
    low, high = np.quantile(means, [0.025, 0.975])
    return float(diff.mean()), float(low), float(high), float((means <= 0).mean())


def wilcoxon(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p-value of the Wilcoxon signed-rank test of a vs b (zero differences dropped)."""
    from scipy.stats import wilcoxon as scipy_wilcoxon

    diff = a - b
    if not np.any(diff):
        return 1.0
    return float(scipy_wilcoxon(a, b, zero_method="wilcox").pvalue)


def seed_ttest(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p-value of the paired t-test of a vs b over seeds (one score per seed each): whether the
    difference stands out against how much the seeds vary. NaN with fewer than two seeds, or when every
    seed's difference is zero (nothing to test)."""
    from scipy.stats import ttest_rel

    if len(a) < 2 or not np.any(a - b):
        return math.nan
    return float(ttest_rel(a, b).pvalue)


def _mean_std(runs: list[Metrics]) -> dict:
    """Mean, standard deviation and the seeds' own scores (in seed order: the spread is read from them) of
    every metric the runs have (a metric without items, e.g. the order with no comparable pair, is left out)."""
    stats = {}
    for k in METRICS:
        if all(r.corpus[k] is not None for r in runs):
            scores = [float(r.corpus[k]) for r in runs]
            stats[k] = {"mean": float(np.mean(scores)),
                        "std": float(np.std(scores, ddof=1)) if len(scores) > 1 else 0.0, "seeds": scores}
    return stats


def _compare(spec: TableSpec, results: dict[tuple[str, int], Metrics], row: Row, metric: str) -> dict:
    """The full model against ``row`` on ``metric``: paired over the test episodes (each episode's score
    averaged over seeds; the difference in points), and over the seeds' scores."""
    episodes = sorted(results[FULL.name, spec.seeds[0]].per_item[metric])

    def per_episode(name: str) -> np.ndarray:
        return np.mean([[results[name, s].per_item[metric][e] for e in episodes] for s in spec.seeds], 0)

    full, other = per_episode(FULL.name), per_episode(row.name)
    mean, low, high, p_boot = paired_bootstrap(full, other, np.random.default_rng(0))
    by_seed = [np.array([results[name, s].corpus[metric] for s in spec.seeds]) for name in (FULL.name, row.name)]
    p_seeds = seed_ttest(*by_seed)
    return {"mean_difference": 100 * mean, "ci95": [100 * low, 100 * high], "p_bootstrap": p_boot,
            "p_wilcoxon": wilcoxon(full, other), "p_seeds": None if math.isnan(p_seeds) else p_seeds}


def aggregate(spec: TableSpec, results: dict[tuple[str, int], Metrics]) -> dict:
    """Mean +- std over seeds of every row, and the tests of the full model against each other main row
    (`TESTED` metrics). ``results``: `bila_model.experiments.table.test_all`'s."""

    def over_seeds(row: Row) -> dict:
        return _mean_std([results[row.name, s] for s in spec.seeds_for(row)])

    first = spec.seeds[0]
    return {"episodes": results[FULL.name, first].corpus["episodes"],
            "methods": {row.name: over_seeds(row) for row in MAIN_ROWS},
            "tests": {row.name: {m: _compare(spec, results, row, m) for m in TESTED} for row in MAIN_ROWS[1:]},
            "generalisation": {row.name: {"split": f"{row.pipeline}/test", "metrics": over_seeds(row),
                                          "episodes": results[row.name, first].corpus["episodes"]}
                               for row in spec.rows if row in GENERALISATION_ROWS}}
