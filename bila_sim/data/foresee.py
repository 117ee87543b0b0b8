"""Counterfactual placements of a stored episode (``bila-sim foresee DIR --episode K``).

The episode's settled scene is rebuilt from the dataset (`bila_sim.data.replay.rebuild`); the
policy draws M candidate placements for it with foresight's own keyed generators
(`bila_sim.episode.foresee.draw_candidates`: the same candidates whoever asks, never the episode's
own draws, which are spent); each candidate, and the episode's stored plan beside them, is
executed R times under the dataset's declared execution noise (`bila_sim.episode.foresee`). The
result (`Foresight`) says each one's risk and which candidate is the safest: what a robot that
could simulate before acting would have done instead of what the stored episode did.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_sim.data.replay import made_with, rebuild, stored_plan
from bila_sim.data.shards import DatasetDir
from bila_sim.episode.foresee import STORED, Risk, candidate_noise, draw_candidates, head_camera, safest, simulate
from bila_sim.episode.futures import Futures, FuturesOptions
from bila_sim.errors import ConfigError
from bila_sim.files import write_text
from bila_sim.world.cameras import CameraInfo

FORESEE_CANDIDATES = 16
"""Candidates simulated by default: with 8 rollouts each, about 10 s an episode on one core."""


@dataclass(frozen=True, eq=False)
class Foresight:
    """Episode ``index``'s stored plan and M candidate placements, each executed ``rollouts`` times under
    the noise model ``noise``; ``scores`` are the candidates' footprint scores on the episode's stored
    attention map (what the policy chooses by), ``futures`` the episode's stored futures (if any)."""

    index: int
    seed: int
    rollouts: int
    noise: FuturesOptions
    camera: CameraInfo
    half: tuple[float, float]
    """Half the target's footprint (m), as the policy places it."""
    stored: Risk
    candidates: tuple[Risk, ...]
    scores: np.ndarray
    futures: Futures | None
    collision: bool
    """Whether the stored episode (the nominal execution of the stored plan) collided."""
    seconds: float

    @property
    def safest(self) -> Risk | None:
        return safest(self.candidates)

    def lines(self) -> list[str]:
        """A short table: the stored plan, then the candidates from the safest to the riskiest."""
        best = self.safest
        stored_p = f"{self.futures.p('collision'):.2f}" if self.futures and self.futures.noisy else "n/a"
        out = [f"episode {self.index}: {len(self.candidates)} candidates and the stored plan, {self.rollouts} noisy "
               f"rollouts each (position sd {self.noise.position_sd * 1000:.0f} mm, yaw sd {self.noise.yaw_sd:g} "
               f"degrees, release sd {self.noise.release_sd * 1000:.0f} mm) in {self.seconds:.0f} s",
               f"stored episode: {'collision' if self.collision else 'safe'}; p(collision) of its futures: {stored_p}",
               f"{'candidate':>10} {'x':>7} {'y':>7} {'yaw':>5} {'attention':>9} {'p(coll)':>7} {'p(major)':>8} "
               f"{'touched':>7} {'ok':>3}"]
        for risk in (self.stored, *sorted(self.candidates, key=lambda r: r.key)):
            name = ("stored" if risk.candidate == STORED
                    else f"{'* ' if risk is best else ''}{risk.candidate}")
            score = self.stored.plan.score if risk.candidate == STORED else float(self.scores[risk.candidate - 1])
            x, y, _ = risk.plan.position
            out.append(f"{name:>10} {x:>7.3f} {y:>7.3f} {math.degrees(risk.plan.yaw) % 360:>5.0f} {score:>9.3f} "
                       f"{_num(risk.p_collision):>7} {_num(risk.p_major):>8} {_num(risk.touched):>7} "
                       f"{len(risk.facts):>3}")
        if best is None:
            out.append("no candidate has an accepted rollout: none is the safest")
        else:
            out.append(f"safest: candidate {best.candidate} (* above): p(collision) {best.p_collision:.2f} against "
                       f"{_num(self.stored.p_collision)} for the stored plan")
        return out

    def to_dict(self) -> dict:
        """The JSON ``--out`` writes (every position in metres, world frame; pixels in the head camera)."""
        best = self.safest

        def row(risk: Risk, score: float) -> dict:
            x, y, z = (float(v) for v in risk.plan.position)
            u, v = (float(p) for p in risk.plan.pixel)
            return {"candidate": risk.candidate, "surface": risk.plan.surface, "position": [x, y, z],
                    "yaw": risk.plan.yaw, "pixel": [u, v], "attention_score": score,
                    "p_collision": _json(risk.p_collision), "p_major": _json(risk.p_major),
                    "touched": _json(risk.touched), "rollouts": len(risk.facts), "rejected": risk.rejected}

        return {"episode": self.index, "seed": self.seed, "rollouts": self.rollouts, "noise": self.noise.__dict__,
                "collision": self.collision,
                "futures_p_collision": _json(self.futures.p("collision")) if self.futures else None,
                "safest": best.candidate if best else None,
                "stored": row(self.stored, self.stored.plan.score),
                "candidates": [row(r, float(self.scores[r.candidate - 1])) for r in self.candidates]}


def _num(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.2f}"


def _json(value: float) -> float | None:
    return None if math.isnan(value) else value


def foresee_counts(data: DatasetDir, candidates: int | None, rollouts: int | None) -> tuple[int, int]:
    """The candidates and rollouts per candidate asked for, defaults filled in (`FORESEE_CANDIDATES`, the
    dataset's ``futures.rollouts``); a clear error when out of range."""
    count = FORESEE_CANDIDATES if candidates is None else candidates
    if not 1 <= count <= 1024:
        raise ConfigError(f"--candidates {count}: ask for 1 to 1024 candidate placements")
    per = made_with(data).futures.rollouts if rollouts is None else rollouts
    if not 1 <= per <= 256:
        raise ConfigError(f"--rollouts {per}: ask for 1 to 256 noisy rollouts per candidate")
    return count, per


def foresee(data_dir: str | Path, episode: int, candidates: int | None = None, rollouts: int | None = None,
            progress: bool = True) -> Foresight:
    """Simulate ``candidates`` (default `FORESEE_CANDIDATES`) candidate placements of episode ``episode`` and
    its stored plan, ``rollouts`` times each (default: the dataset's ``futures.rollouts``)."""
    data = DatasetDir(data_dir)
    count, per = foresee_counts(data, candidates, rollouts)
    start = time.perf_counter()
    scene, record, config, _ = rebuild(data, episode)
    noise = config.futures
    try:
        cam = head_camera(scene)
        found = draw_candidates(config.policy, scene, data.seed, episode, count)
        scores = found.scores(record.attention, cam)
        size, shape = scene.target.size, record.attention.shape
        plans = [stored_plan(record)] + [found.plan(i, cam, float(scores[i]), "low", size, shape)
                                         for i in range(count)]
        bar = tqdm(total=len(plans) * per, unit="rollout", disable=not progress)
        risks = [simulate(scene, c, plan, config.motion,
                          [candidate_noise(data.seed, episode, c, r, noise) for r in range(1, per + 1)],
                          lambda: bar.update(1))
                 for c, plan in enumerate(plans)]
        bar.close()
    finally:
        scene.close()
    return Foresight(episode, data.seed, per, noise, cam, found.half, risks[0], tuple(risks[1:]), scores,
                     record.futures, bool(record.collision), time.perf_counter() - start)


def check_out(path: str | Path) -> Path:
    """``path`` if its folder exists (checked before simulating, so that a typo costs nothing)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: folder {path.parent} does not exist; create it first")
    return path


def write_foresight(foresight: Foresight, path: str | Path) -> None:
    """Write ``foresight.to_dict()`` as JSON to ``path`` (atomically)."""
    write_text(check_out(path), json.dumps(foresight.to_dict(), indent=1) + "\n")
