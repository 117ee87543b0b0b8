"""Minimal pairs (``bila-sim foresee DIR --pairs NAME[/PART]``): one scene, two placements a few
millimetres apart, two different futures.

A predictor that reads the scene coarsely (which obstacles are near, which mode the policy chose)
gives two placements of one scene the same risk; the futures say where millimetres decide. Every
episode of the chosen split part that has futures (`bila-sim futures`) gives pairs: its stored plan
(rollout 0, executed exactly) against each of its noisy rollouts whose facts (collision, obstacles
touched, primary obstacle, consequences: `bila_sim.episode.futures.FutureFacts.key`, what
`Futures.stable` compares) differ from the stored plan's, keeping for each different set of facts
the rollout nearest to the plan, and only those within `MAX_DISTANCE` of it. Both members are
placements the robot could have been asked to execute (position, yaw, release height) with the
outcome the simulator gave that placement.

The pair's *riskier* member is the one of greater `severity` (a collision, then more obstacles that
tip over, fall off or roll, then more obstacles touched, then more consequences); pairs of equal
severity (other obstacles, the same number) are kept but not ordered. `score_pairs` scores a
predictor's risk of each member pair by pair: 1 when it rates the riskier member higher, 0.5 for a
tie, 0 otherwise, averaged over the ordered pairs (and by what decides the order). Which member is
the stored plan is drawn at random per pair (keyed, `PAIRS_KEY`), so that "the first is riskier"
says nothing. The file (``DIR/futures/minimal-pairs-NAME-PART.json``) holds the pairs and the scores
of the base rates (`base_rates`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bila_sim.data.replay import made_with
from bila_sim.data.schema import FUTURES, SCHEMA_VERSION
from bila_sim.data.shards import DatasetDir, DatasetError, ShardReader
from bila_sim.episode.foresee import MAJOR_KINDS
from bila_sim.episode.futures import FutureFacts, Futures, future_facts
from bila_sim.episode.policy import Candidates
from bila_sim.facts import FIRST_OBSTACLE_ID
from bila_sim.files import write_text
from bila_sim.world.cameras import CameraInfo
from bila_sim.world.catalog import get_object

MAX_DISTANCE = 0.02
"""The most two members' footprint centres are apart (m)."""
PAIRS_KEY = 29_082
"""Middle spawn key of the draw that orders each pair's members."""
PAIRS_FORMAT = "bila-minimal-pairs"
DIFFERENCES = ("collision", "major", "touched", "consequences")
"""What decides a pair's order, in `severity`'s order."""


def severity(facts: FutureFacts) -> tuple[int, int, int, int]:
    """How bad a future is, compared left to right: a collision, the obstacles that tip over, fall off
    or roll, the obstacles touched, the consequences."""
    majors = {s for kind, s, _ in facts.consequences if kind in MAJOR_KINDS and s >= FIRST_OBSTACLE_ID}
    return (int(facts.collision), len(majors), len(facts.touched), len(facts.consequences))


@dataclass(frozen=True)
class Member:
    """One placement of a pair and its future: ``rollout`` 0 is the stored plan, others the noisy
    rollout it was executed as (a predictor must read only the placement: position, yaw, release)."""

    rollout: int
    position: tuple[float, float, float]
    yaw: float
    release_height: float
    facts: FutureFacts

    def to_dict(self) -> dict:
        f = self.facts
        return {"rollout": self.rollout, "position": list(self.position), "yaw": self.yaw,
                "release_height": self.release_height, "collision": f.collision, "touched": sorted(f.touched),
                "primary": f.primary, "consequences": sorted(list(c) for c in f.consequences),
                "interactions": sorted(list(c) for c in f.interactions), "severity": list(severity(f))}

    @classmethod
    def from_dict(cls, d: dict) -> Member:
        facts = FutureFacts(bool(d["collision"]), frozenset(d["touched"]), int(d["primary"]),
                            frozenset((str(k), int(s), int(o)) for k, s, o in d["consequences"]),
                            frozenset((str(k), int(s), int(o)) for k, s, o in d["interactions"]))
        return cls(int(d["rollout"]), tuple(float(v) for v in d["position"]), float(d["yaw"]),
                   float(d["release_height"]), facts)


@dataclass(frozen=True)
class Pair:
    """Two placements of episode ``episode``'s scene (``mode``: the policy's mode for the stored plan)."""

    episode: int
    mode: str
    a: Member
    b: Member

    @property
    def distance(self) -> float:
        return math.hypot(self.a.position[0] - self.b.position[0], self.a.position[1] - self.b.position[1])

    @property
    def riskier(self) -> str | None:
        """"a" or "b", the member of greater severity; None when both are as severe."""
        sa, sb = severity(self.a.facts), severity(self.b.facts)
        return None if sa == sb else ("a" if sa > sb else "b")

    @property
    def decided_by(self) -> str | None:
        """The first of `DIFFERENCES` in which the members' severities differ."""
        sa, sb = severity(self.a.facts), severity(self.b.facts)
        return next((name for name, x, y in zip(DIFFERENCES, sa, sb, strict=True) if x != y), None)

    def to_dict(self) -> dict:
        return {"episode": self.episode, "mode": self.mode, "distance": self.distance, "riskier": self.riskier,
                "decided_by": self.decided_by, "a": self.a.to_dict(), "b": self.b.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> Pair:
        return cls(int(d["episode"]), str(d["mode"]), Member.from_dict(d["a"]), Member.from_dict(d["b"]))


def episode_pairs(index: int, mode: str, placement: Sequence[float], release_height: float, futures: Futures,
                  seed: int) -> list[Pair]:
    """The pairs of one episode (see the module docstring): ``placement`` its stored (x, y, z, yaw)."""
    x, y, z, yaw = (float(v) for v in placement)
    nominal = Member(0, (x, y, z), yaw, release_height, future_facts(futures.rollouts[0].outcomes))
    nearest: dict[tuple, Member] = {}
    for rollout in futures.rollouts[1:]:
        if not rollout.ok:
            continue
        facts = future_facts(rollout.outcomes)
        dx, dy, dyaw, dz = (float(v) for v in rollout.noise)
        if facts.key == nominal.facts.key or math.hypot(dx, dy) > MAX_DISTANCE:
            continue
        member = Member(rollout.index, (x + dx, y + dy, z), yaw + dyaw, min(max(release_height + dz, 0.0), 0.5),
                        facts)
        old = nearest.get(facts.key)
        if old is None or math.hypot(dx, dy) < math.hypot(old.position[0] - x, old.position[1] - y):
            nearest[facts.key] = member
    out = []
    for member in sorted(nearest.values(), key=lambda m: m.rollout):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, PAIRS_KEY, member.rollout)))
        first, second = (member, nominal) if rng.random() < 0.5 else (nominal, member)
        out.append(Pair(index, mode, first, second))
    return out


# ---- scoring ------------------------------------------------------------------------------------------


Predictor = Callable[[Pair, Member], float]
"""A predictor: the risk it gives one member of a pair (higher: riskier)."""


def score_pairs(pairs: Sequence[Pair], risk: Predictor) -> dict:
    """How often ``risk`` rates the riskier member higher (ties count half), over the ordered pairs and by
    what decides their order; None where there are no such pairs."""
    credit: dict[str, list[float]] = {name: [] for name in ("all", *DIFFERENCES)}
    for pair in pairs:
        which = pair.riskier
        if which is None:
            continue
        hi, lo = (pair.a, pair.b) if which == "a" else (pair.b, pair.a)
        r_hi, r_lo = risk(pair, hi), risk(pair, lo)
        value = 1.0 if r_hi > r_lo else 0.5 if r_hi == r_lo else 0.0
        credit["all"].append(value)
        credit[pair.decided_by].append(value)
    return {name: {"pairs": len(values), "score": sum(values) / len(values) if values else None}
            for name, values in credit.items()}


def attention_risk(views: dict[int, tuple[np.ndarray, CameraInfo, tuple[float, float]]]) -> Predictor:
    """The policy's own rule as a predictor: the mean of the episode's stored attention map over the
    member's footprint (``views``: each episode's map, head camera and target footprint half sizes)."""
    def risk(pair: Pair, member: Member) -> float:
        attention, cam, half = views[pair.episode]
        found = Candidates(np.zeros(1, np.int64), np.array([member.position[:2]]), np.array([member.position[2]]),
                           np.array([member.yaw]), half)
        return float(found.scores(attention, cam)[0])
    return risk


BASE_RATES = {
    "chance": "any constant (or random) risk: every pair a tie",
    "placement mode": "1 for a plan the policy chose in its high-attention mode, else 0 (known before acting)",
    "policy attention": "the episode's stored attention map (the geometric rule reads the true segmentation "
                        "and depth) averaged over the member's footprint, as the policy scores a candidate",
}
"""The base rates written beside the pairs, and what each reads."""


def base_rates(pairs: Sequence[Pair], views: dict[int, tuple[np.ndarray, CameraInfo, tuple[float, float]]]
               ) -> dict[str, dict]:
    """`score_pairs` of every `BASE_RATES` predictor."""
    rules: dict[str, Predictor] = {"chance": lambda pair, member: 0.0,
                              "placement mode": lambda pair, member: float(pair.mode == "high"),
                              "policy attention": attention_risk(views)}
    return {name: {"reads": BASE_RATES[name], **score_pairs(pairs, rule)} for name, rule in rules.items()}


# ---- the file ---------------------------------------------------------------------------------------


def pairs_path(root: str | Path, name: str, part: str) -> Path:
    return Path(root) / FUTURES / f"minimal-pairs-{name}-{part}.json"


@dataclass(frozen=True)
class PairsSummary:
    path: Path
    episodes: int
    """Episodes of the part that have futures with noisy rollouts."""
    with_pairs: int
    pairs: list[Pair]
    rates: dict[str, dict]

    def lines(self) -> list[str]:
        ordered = sum(p.riskier is not None for p in self.pairs)
        out = [f"wrote {self.path}: {len(self.pairs)} minimal pairs ({ordered} ordered by severity) from "
               f"{self.with_pairs} of {self.episodes} episodes with futures",
               f"{'base rate':<18} {'all':>6} " + " ".join(f"{d:>12}" for d in DIFFERENCES)]
        for name, scores in self.rates.items():
            out.append(f"{name:<18} {_cell(scores['all']):>6} "
                       + " ".join(f"{_cell(scores[d]):>12}" for d in DIFFERENCES))
        return out + ["(score: share of ordered pairs whose riskier member the rule rates higher, ties half; "
                      "pairs in brackets)"]


def _cell(s: dict) -> str:
    return "n/a" if s["score"] is None else f"{s['score']:.3f} ({s['pairs']})"


def write_pairs(root: str | Path, split: str) -> PairsSummary:
    """Find the minimal pairs of split part ``split`` (``NAME/PART``, or ``NAME`` for its test part) and write
    them with their base rates' scores into ``DIR/futures/minimal-pairs-NAME-PART.json``."""
    data = DatasetDir(root)
    name, _, part = split.partition("/")
    part = part or "test"
    indices = data.select(f"{name}/{part}", "--pairs")
    release = made_with(data).motion.release_height
    pairs: list[Pair] = []
    views: dict[int, tuple[np.ndarray, CameraInfo, tuple[float, float]]] = {}
    episodes = 0
    for shard in data.manifest["shards"]:
        futures_reader = data.futures_reader(shard["file"])
        if futures_reader is None:
            continue
        with futures_reader, ShardReader(data.path / shard["file"]) as reader:
            for row, k in enumerate(reader.column("index").tolist()):
                if k not in indices:
                    continue
                futures = futures_reader.episode(row)
                if not futures.noisy:
                    continue
                episodes += 1
                fields = reader.read(row, ("placement", "placement_mode", "attention", "head_intrinsics",
                                           "head_extrinsics", "target"))
                found = episode_pairs(k, fields["placement_mode"], fields["placement"], release, futures, data.seed)
                if found:
                    h, w = fields["attention"].shape
                    size = get_object(fields["target"], "target").size
                    views[k] = (fields["attention"], CameraInfo.from_stored("head", fields["head_intrinsics"],
                                                                            fields["head_extrinsics"], w, h),
                                (size[0] / 2, size[1] / 2))
                    pairs += found
    if not episodes:
        raise DatasetError(f"no episode of {name}/{part} in {data.path} has futures with noisy rollouts: run "
                           f"`bila-sim futures {data.path} --split {name}/{part}` first")
    rates = base_rates(pairs, views)
    path = pairs_path(data.path, name, part)
    document = {"format": PAIRS_FORMAT, "schema_version": SCHEMA_VERSION, "seed": data.seed,
                "dataset_sha256": data.content_sha256(), "split": name, "part": part,
                "command": f"bila-sim foresee {data.path} --pairs {name}/{part}",
                "max_distance": MAX_DISTANCE, "noise": made_with(data).futures.__dict__,
                "episodes": episodes, "episodes_with_pairs": len(views),
                "scoring": "per ordered pair: 1 if the riskier member is rated higher, 0.5 for a tie, 0 otherwise",
                "base_rates": rates, "pairs": [p.to_dict() for p in pairs]}
    write_text(path, json.dumps(document, indent=1) + "\n")
    return PairsSummary(path, episodes, len(views), pairs, rates)


def read_pairs(path: str | Path) -> list[Pair]:
    """The pairs of a file `write_pairs` wrote (to score a predictor with `score_pairs`)."""
    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        raise DatasetError(f"{path} is missing or unreadable ({error}); write it with `bila-sim foresee DIR "
                           "--pairs NAME/PART`") from None
    if document.get("format") != PAIRS_FORMAT:
        raise DatasetError(f"{path} is not a minimal-pairs file; write one with `bila-sim foresee DIR --pairs "
                           "NAME/PART`")
    return [Pair.from_dict(p) for p in document["pairs"]]

