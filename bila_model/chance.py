"""Scores that respect chance: forecasts and captions scored against an episode's rollouts, not its one sample.

A stored episode is one sample of its future. `bila-sim futures` adds *noisy rollouts*: the
same plan executed under the declared execution noise (`bila_sim.FuturesOptions`), each a
sample of what the placement leads to. Every score here is an expectation over them: an
episode's noisy rollouts j = 1..n, each weighing 1/n, so that every episode counts once
whatever its number of accepted rollouts. Each rollout's outcome list is read exactly as
the nominal one is (`rollout_truths`: a `bila_model.metrics.GroundTruth` per rollout).

Probabilities (`Forecast`, scored by `forecast_scores`) are of three kinds of binary fact:

* ``collision``: the episode collides (`bila_sim.is_collision`);
* ``touched``: each obstacle instance of the scene is touched (`bila_sim.touched_obstacles`);
* ``consequence``: each (catalogue name, kind) of the scene's target and obstacle names and the
  major states tips over / falls off / rolls (`bila_model.metrics.MAJOR_STATES`, what captions
  state and the grounded scores check) befalls some instance of that name, plus any such pair a
  forecast gives a probability or a rollout has.

For a probability p of a fact and its outcomes y_j (1 when it holds in rollout j):

* ``brier``: the weighted mean of (p - y_j)^2. For one p per episode it is
  (p - q)^2 + q(1 - q), q the rollouts' frequency: the second term is chance, which no
  forecast removes;
* ``log_loss``: the weighted mean of -(y_j ln p + (1 - y_j) ln(1 - p)) in nats, p clipped to
  [`LOG_LOSS_EPS`, 1 - `LOG_LOSS_EPS`] so that one confident miss costs ln(1 / 0.01) = 4.6 nats
  rather than infinity (0/1 forecasts are common here: rules and captions say yes or no);
* ``ece``: expected calibration error over `RELIABILITY_BINS` equal-width bins of p:
  sum over bins of (bin weight / total weight) * |mean p - mean y| (`reliability`, which also
  returns the bins for a reliability diagram).

Captions (`expected_grounded`) are read once (`bila_model.metrics.stated_facts`, the grounded
scores' own reading) and scored against every rollout as the grounded scores score them
against the nominal outcome: precision of the obstacles / consequences said against what
happened in rollout j, recall of what every reference of rollout j would state. Per item,
``expected_obstacle_f1`` etc. are the mean over rollouts of that rollout's F1; the corpus value
is the F1 of the expected counts pooled over items (each item's counts averaged over its
rollouts, then summed), which is what the pooled F1 of one draw of every episode's future
concentrates around on a large split (a ratio of sums of independent terms).

The ceiling (`leave_one_out`): the simulator's own distribution, scored on held-out rollouts.
For each noisy rollout j of an episode, the forecast is the frequencies of the other rollouts
(`frequencies`) and the caption is the best caption of them (`best_facts`: every fact that
holds in at least half of the others), both scored against rollout j alone. With n rollouts the
frequencies are multiples of 1/(n - 1), so the ceiling is that of a predictor that has seen
n - 1 samples of the future: a lower bound on the best possible score, close to it when the
future is settled and looser the more it hinges on the noise.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from bila_model.metrics import MAJOR_STATES, GroundTruth, StatedFacts, grounded_counts, pooled_f1
from bila_sim import FIRST_OBSTACLE_ID, TARGET_ID, ConfigError, DatasetDir, is_collision, touched_obstacles

if TYPE_CHECKING:
    from pathlib import Path

    from bila_sim import Futures

LOG_LOSS_EPS = 0.01
RELIABILITY_BINS = 10
FORECAST_KINDS = ("collision", "touched", "consequence")
PROBABILITY_SCORES = ("brier", "log_loss", "ece")
CHANCE_METRICS = tuple(f"{k}_{s}" for k in FORECAST_KINDS for s in PROBABILITY_SCORES)
"""The keys of `forecast_scores` (None where a row makes no forecast of that kind)."""
EXPECTED_METRICS = ("expected_obstacle_f1", "expected_consequence_f1", "expected_f1", "expected_collision")
"""The keys of `expected_grounded`: the expected F1s (%; ``expected_f1`` pools both kinds of fact) and
the expected share of rollouts whose collision label the caption states rightly (%)."""


# ---- scores of probabilities --------------------------------------------------------------------------


def _arrays(p, y, weights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``p``, ``y`` and the weights (1 each by default) as float arrays, checked."""
    p, y = np.asarray(p, np.float64).ravel(), np.asarray(y, np.float64).ravel()
    w = np.ones_like(p) if weights is None else np.asarray(weights, np.float64).ravel()
    if not (len(p) == len(y) == len(w)) or not len(p):
        raise ConfigError(f"scoring probabilities needs as many outcomes and weights as probabilities, at least one "
                          f"(got {len(p)}, {len(y)}, {len(w)})")
    if np.any((p < 0) | (p > 1) | ~np.isfinite(p)):
        raise ConfigError("probabilities must lie in [0, 1]; clip or fix the forecast")
    if np.any((y != 0) & (y != 1)):
        raise ConfigError("outcomes must be 0 or 1 (one per rollout), not frequencies")
    if np.any(w < 0) or w.sum() <= 0:
        raise ConfigError("weights must be non-negative with a positive sum")
    return p, y, w


def brier_score(p, y, weights=None) -> float:
    """The weighted mean of (p - y)^2 over forecasts ``p`` and their 0/1 outcomes ``y``."""
    p, y, w = _arrays(p, y, weights)
    return float(np.sum(w * (p - y) ** 2) / w.sum())


def log_loss(p, y, weights=None, eps: float = LOG_LOSS_EPS) -> float:
    """The weighted mean of -(y ln p + (1 - y) ln(1 - p)), nats, with p clipped to [eps, 1 - eps]."""
    p, y, w = _arrays(p, y, weights)
    q = np.clip(p, eps, 1 - eps)
    return float(-np.sum(w * (y * np.log(q) + (1 - y) * np.log(1 - q))) / w.sum())


@dataclass(frozen=True)
class ReliabilityBin:
    """One bin of a reliability diagram: p in [low, high) (the last bin includes 1), the total weight
    of its forecasts, their weighted mean p and the weighted mean of their outcomes."""

    low: float
    high: float
    weight: float
    predicted: float
    observed: float


@dataclass(frozen=True)
class Reliability:
    """Expected calibration error and the non-empty bins it is computed from."""

    ece: float
    bins: tuple[ReliabilityBin, ...]

    def to_dict(self) -> dict:
        return {"ece": self.ece, "bins": [vars(b) for b in self.bins]}


def reliability(p, y, weights=None, bins: int = RELIABILITY_BINS) -> Reliability:
    """`Reliability` of forecasts ``p`` with 0/1 outcomes ``y``: ECE = sum over `bins` equal-width
    bins of (bin weight / total weight) * |mean p - mean y| in the bin."""
    p, y, w = _arrays(p, y, weights)
    if bins < 1:
        raise ConfigError(f"a reliability diagram needs at least one bin, not {bins}")
    which = np.minimum((p * bins).astype(np.int64), bins - 1)
    out, ece = [], 0.0
    for b in range(bins):
        m = which == b
        weight = float(w[m].sum())
        if weight <= 0:
            continue
        predicted, observed = float(np.sum(w[m] * p[m]) / weight), float(np.sum(w[m] * y[m]) / weight)
        out.append(ReliabilityBin(b / bins, (b + 1) / bins, weight, predicted, observed))
        ece += weight * abs(predicted - observed)
    return Reliability(ece / float(w.sum()), tuple(out))


# ---- forecasts, and what they are scored against --------------------------------------------------------


@dataclass(frozen=True)
class Forecast:
    """What a row says of one episode's future as probabilities (the module doc's three kinds). A fact a
    mapping leaves out has probability 0; ``None`` says the row forecasts nothing of that kind (its
    scores are then n/a)."""

    collision: float | None
    touched: Mapping[int, float] | None = None
    """Obstacle instance id -> p(touched)."""
    consequences: Mapping[tuple[str, str], float] | None = None
    """(catalogue name, tips_over / falls_off / rolls) -> p."""


def dataset_futures(data_dir: str | Path, indices: Sequence[int]) -> dict[int, Futures]:
    """The futures of the episodes ``indices`` that have some (`bila_sim.DatasetDir.futures`), read one
    futures file at a time (`bila_sim.DatasetDir.futures_reader`): what the scores over rollouts need of a
    whole split."""
    data, wanted, out = DatasetDir(data_dir), set(indices), {}
    for shard in data.manifest["shards"]:
        reader = data.futures_reader(shard["file"])
        if reader is None:
            continue
        with reader:
            out.update((f.index, f) for f in reader.all() if f.index in wanted and f.rollouts)
    return out


def rollout_truths(futures: Futures, names: Mapping[int, str]) -> tuple[GroundTruth, ...]:
    """Each accepted noisy rollout of ``futures`` as a `GroundTruth` of the episode (``names``: its
    instance id -> catalogue name), read as the nominal outcome list is."""
    return tuple(GroundTruth(list(r.outcomes), dict(names), is_collision(r.outcomes)) for r in futures.noisy)


def _consequences(truth: GroundTruth) -> set[tuple[str, str]]:
    return truth.consequences()[0]


def _universe(kind: str, made: Sequence[Forecast], truths: Sequence[GroundTruth]) -> list | None:
    """The facts of ``kind`` one episode is scored on, the same for each of its rollouts (None: not forecast):
    its obstacle instances; or its target's and obstacles' names x the major states, with every pair that a
    forecast gives a probability or a rollout has."""
    if kind == "collision":
        return None if any(f.collision is None for f in made) else [None]
    names = truths[0].names
    if kind == "touched":
        if any(f.touched is None for f in made):
            return None
        obstacles = {i for i in names if i >= FIRST_OBSTACLE_ID}
        stray = {i for f in made for i in f.touched} - obstacles
        if stray:
            raise ConfigError(f"a touch forecast names instances {sorted(stray)} that are not obstacles of the episode")
        return sorted(obstacles)
    if any(f.consequences is None for f in made):
        return None
    grid = {(n, k) for i, n in names.items() if i >= TARGET_ID for k in MAJOR_STATES}
    given = {c for f in made for c, p in f.consequences.items() if p > 0}
    return sorted(grid | given | set().union(*(_consequences(t) for t in truths)))


def _outcomes(kind: str, facts: list, forecast: Forecast, truth: GroundTruth) -> list[tuple[float, bool]]:
    """(p, holds in this rollout) of each of ``facts`` (`_universe`)."""
    if kind == "collision":
        return [(float(forecast.collision), truth.collision)]
    if kind == "touched":
        hit = touched_obstacles(truth.outcomes)
        return [(forecast.touched.get(i, 0.0), i in hit) for i in facts]
    happened = _consequences(truth)
    return [(forecast.consequences.get(c, 0.0), c in happened) for c in facts]


@dataclass(frozen=True)
class ChanceResult:
    """`forecast_scores`: corpus scores (`CHANCE_METRICS`), the reliability of each kind forecast, the
    episodes scored, and per item (episode) its Brier score of each kind (for paired tests)."""

    corpus: dict[str, float | None]
    reliability: dict[str, Reliability]
    episodes: int
    per_item: dict[str, dict[Hashable, float]]


def _aligned(key: Hashable, made: Sequence, truths: Sequence[GroundTruth], what: str) -> None:
    if len(made) != len(truths) or not truths:
        raise ConfigError(f"episode {key!r}: {len(made)} {what} for {len(truths)} rollouts; give one per noisy "
                          "rollout (an episode with no rollouts cannot be scored)")


def _kind_rows(kind: str, forecasts: Mapping[Hashable, Sequence[Forecast]],
               truths: Mapping[Hashable, Sequence[GroundTruth]]) -> tuple[list, list, list, dict] | None:
    """(p, y, weight) of every (episode, fact, rollout) of ``kind``, and each episode's Brier score;
    None when some episode's forecast says nothing of ``kind``."""
    p, y, w, items = [], [], [], {}
    for key, made in forecasts.items():
        facts = _universe(kind, made, truths[key])
        if facts is None:
            return None
        start = len(p)
        for forecast, truth in zip(made, truths[key], strict=True):
            for q, holds in _outcomes(kind, facts, forecast, truth):
                p.append(q)
                y.append(float(holds))
                w.append(1.0 / len(made))
        if len(p) > start:
            items[key] = brier_score(p[start:], y[start:], w[start:])
    return p, y, w, items


def forecast_scores(forecasts: Mapping[Hashable, Sequence[Forecast]],
                    truths: Mapping[Hashable, Sequence[GroundTruth]]) -> ChanceResult:
    """Brier score, log-loss and ECE of every kind of fact the forecasts give, against the rollouts.

    ``forecasts[key][j]`` is what is predicted for rollout j of episode ``key`` (the same forecast
    repeated for a row that does not know the rollouts; the leave-one-out forecast for the ceiling),
    ``truths[key][j]`` that rollout (`rollout_truths`). Each (episode, fact) weighs 1 in total."""
    if set(forecasts) != set(truths):
        raise ConfigError("forecasts and rollouts must be of the same episodes")
    for key, made in forecasts.items():
        _aligned(key, made, truths[key], "forecasts")
    corpus: dict[str, float | None] = dict.fromkeys(CHANCE_METRICS)
    curves: dict[str, Reliability] = {}
    per_item: dict[str, dict[Hashable, float]] = {}
    for kind in FORECAST_KINDS:
        rows = _kind_rows(kind, forecasts, truths)
        if rows is None or not rows[0]:
            continue
        p, y, w, per_item[f"{kind}_brier"] = rows
        corpus[f"{kind}_brier"], corpus[f"{kind}_log_loss"] = brier_score(p, y, w), log_loss(p, y, w)
        curves[kind] = reliability(p, y, w)
        corpus[f"{kind}_ece"] = curves[kind].ece
    return ChanceResult(corpus, curves, len(forecasts), per_item)


# ---- captions over the rollouts -------------------------------------------------------------------------


def expected_grounded(said: Mapping[Hashable, Sequence[StatedFacts]],
                      truths: Mapping[Hashable, Sequence[GroundTruth]]) -> tuple[dict[str, float | None],
                                                                                 dict[str, dict[Hashable, float]]]:
    """(corpus, per item) `EXPECTED_METRICS` of what captions state (``said[key][j]``: what is said for
    rollout j, the same caption's facts repeated, or the ceiling's leave-one-out best caption) against
    the rollouts ``truths[key]`` (see the module doc)."""
    if set(said) != set(truths):
        raise ConfigError("captions and rollouts must be of the same episodes")
    pooled = {"obstacle": np.zeros(4), "consequence": np.zeros(4)}
    per_item: dict[str, dict[Hashable, float]] = {k: {} for k in EXPECTED_METRICS}
    for key, facts in said.items():
        _aligned(key, facts, truths[key], "captions")
        n = len(facts)
        f1s = dict.fromkeys(("expected_obstacle_f1", "expected_consequence_f1", "expected_f1"), 0.0)
        right = 0.0
        for stated, truth in zip(facts, truths[key], strict=True):
            obstacle = grounded_counts(stated.obstacles, truth.touched_obstacles())
            consequence = grounded_counts(stated.consequences, truth.consequences())
            pooled["obstacle"] += obstacle / n
            pooled["consequence"] += consequence / n
            f1s["expected_obstacle_f1"] += pooled_f1(obstacle) / n
            f1s["expected_consequence_f1"] += pooled_f1(consequence) / n
            f1s["expected_f1"] += pooled_f1(obstacle + consequence) / n
            right += (stated.contact == truth.collision) / n
        for name, value in f1s.items():
            per_item[name][key] = value
        per_item["expected_collision"][key] = right
    if not said:
        return dict.fromkeys(EXPECTED_METRICS), per_item
    corpus = {"expected_obstacle_f1": 100 * pooled_f1(pooled["obstacle"]),
              "expected_consequence_f1": 100 * pooled_f1(pooled["consequence"]),
              "expected_f1": 100 * pooled_f1(pooled["obstacle"] + pooled["consequence"]),
              "expected_collision": 100 * float(np.mean(list(per_item["expected_collision"].values())))}
    return corpus, per_item


def caption_forecast(facts: StatedFacts, names: Mapping[int, str]) -> Forecast:
    """A caption's statements as 0/1 probabilities: collision when it states a contact, touched for every
    obstacle instance of a name it says takes part, and each consequence it states."""
    return Forecast(float(facts.contact),
                    {i: 1.0 for i, n in names.items() if i >= FIRST_OBSTACLE_ID and n in facts.obstacles},
                    {c: 1.0 for c in facts.consequences})


# ---- the ceiling ----------------------------------------------------------------------------------------


def frequencies(truths: Sequence[GroundTruth]) -> Forecast:
    """The simulator's distribution over ``truths`` (rollouts of one episode): how often each fact holds."""
    if not truths:
        raise ConfigError("the frequencies of no rollouts are undefined; give at least one")
    n = len(truths)
    touched: dict[int, float] = {}
    consequences: dict[tuple[str, str], float] = {}
    for t in truths:
        for i in touched_obstacles(t.outcomes):
            touched[i] = touched.get(i, 0.0) + 1 / n
        for c in _consequences(t):
            consequences[c] = consequences.get(c, 0.0) + 1 / n
    return Forecast(sum(t.collision for t in truths) / n, touched, consequences)


def best_facts(truths: Sequence[GroundTruth]) -> StatedFacts:
    """The best caption of ``truths`` (rollouts of one episode): every obstacle (by name) that takes part
    and every consequence that happens in at least half of them, and a contact if at least half collide."""
    if not truths:
        raise ConfigError("the best caption of no rollouts is undefined; give at least one")
    half = len(truths) / 2

    def common(sets: list[set]) -> frozenset:
        every = set().union(*sets)
        return frozenset(x for x in every if sum(x in s for s in sets) >= half)

    return StatedFacts(common([t.touched_obstacles()[0] for t in truths]), common([_consequences(t) for t in truths]),
                       sum(t.collision for t in truths) >= half)


def leave_one_out(truths: Sequence[GroundTruth]) -> tuple[list[Forecast], list[StatedFacts]]:
    """The ceiling's forecast and caption for each rollout j of one episode: `frequencies` and
    `best_facts` of the other rollouts (at least two rollouts needed)."""
    if len(truths) < 2:
        raise ConfigError(f"leaving one rollout out needs at least 2 noisy rollouts, not {len(truths)}; "
                          "run `bila-sim futures DIR --rollouts K` with K >= 2")
    others = [[t for i, t in enumerate(truths) if i != j] for j in range(len(truths))]
    return [frequencies(o) for o in others], [best_facts(o) for o in others]
