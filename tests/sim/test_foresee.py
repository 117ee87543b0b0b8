"""Counterfactual placements (`bila_sim.foresee`, ``bila-sim foresee``), minimal pairs and the closed-loop
benchmark, on the tiny dataset (real scenes, real physics, real futures)."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bila_sim
from bila_sim.data import DatasetDir
from bila_sim.data.minimal_pairs import MAX_DISTANCE, pairs_path, read_pairs, score_pairs, severity
from bila_sim.data.replay import rebuild, stored_plan
from bila_sim.episode.foresee import Risk, candidate_noise, is_major, safest
from bila_sim.episode.futures import Rollout, future_facts, run_rollout
from bila_sim.episode.policy import GeometricAttention, PlacementPolicy
from bila_sim.episode.run import act
from bila_sim.world.scene import make_scene

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True)


def _test_episode(data_dir: Path) -> int:
    return DatasetDir(data_dir).splits()["cam"]["test"][0]


@pytest.fixture(scope="module")
def foresight(tiny_data) -> bila_sim.Foresight:
    return bila_sim.foresee(tiny_data, _test_episode(tiny_data), candidates=4, rollouts=2, progress=False)


# ---- the policy's candidates, drawn apart from the choice ---------------------------------------------


def test_the_policy_plans_from_its_candidates_with_the_same_draws():
    scene = make_scene(3, destination="desk")
    try:
        obs = scene.observe()
        attention = GeometricAttention()(scene, obs)
        policy = PlacementPolicy()
        plan = policy.plan(scene, obs, attention, np.random.default_rng(5))
        rng = np.random.default_rng(5)
        found = policy.sample_candidates(scene, rng)
        scores = found.scores(attention, obs.head_camera)
        i, mode = policy.choose(scores, rng)
    finally:
        scene.close()
    assert len(found) == policy.candidates and (plan.surface, plan.mode, plan.score) == (found.surface[i], mode,
                                                                                          scores[i])
    assert np.array_equal(plan.position, [*found.xy[i], found.z[i]]) and plan.yaw == found.yaw[i]


# ---- foresee -------------------------------------------------------------------------------------------


def test_candidates_and_rollouts_are_keyed_and_asking_for_more_keeps_them(tiny_data, foresight):
    more = bila_sim.foresee(tiny_data, foresight.index, candidates=5, rollouts=3, progress=False)
    assert len(more.candidates) == 5 and all(len(r.rollouts) == 3 for r in (more.stored, *more.candidates))
    for few, many in zip((foresight.stored, *foresight.candidates), (more.stored, *more.candidates), strict=False):
        assert np.array_equal(few.plan.position, many.plan.position) and few.plan.yaw == many.plan.yaw
        assert [(r.noise.tolist(), r.outcomes) for r in few.rollouts] == [(r.noise.tolist(), r.outcomes)
                                                                          for r in many.rollouts[:2]]


def test_each_rollout_is_the_plan_executed_under_its_own_noise(tiny_data, foresight):
    data = DatasetDir(tiny_data)
    record = data.record(foresight.index)
    assert np.array_equal(foresight.stored.plan.position, record.placement[:3])
    assert np.allclose(foresight.camera.extrinsics, record.head_extrinsics, atol=1e-5)
    scene, _, config, _ = rebuild(data, foresight.index)
    try:
        for risk in (foresight.stored, foresight.candidates[-1]):
            noise = candidate_noise(data.seed, foresight.index, risk.candidate, 2, config.futures)
            again = run_rollout(scene, risk.plan, config.motion, 2, noise)
            assert again.outcomes == risk.rollouts[1].outcomes and np.array_equal(noise, risk.rollouts[1].noise)
    finally:
        scene.close()
    for risk in foresight.candidates:  # every candidate stands on a board, seen by the head camera
        u, v = risk.plan.pixel
        assert 0 <= u < record.rgb.shape[1] and 0 <= v < record.rgb.shape[0]
        assert risk.plan.position[2] in {s.center[2] for s in scene.surfaces}


def test_risk_counts_the_accepted_rollouts_and_the_safest_is_the_least_risky(tiny_data, foresight):
    data = DatasetDir(tiny_data)
    records = [data.record(k) for parts in data.splits()["cam"].values() for k in parts]
    hit = next(r for r in records if r.collision)
    calm = next(r for r in records if not r.collision)
    rollouts = (Rollout(1, np.zeros(4), "ok", hit.outcomes, 10), Rollout(2, np.zeros(4), "ok", calm.outcomes, 10),
                Rollout(3, np.zeros(4), "exploded", (), 0))
    risk = Risk(1, stored_plan(hit), rollouts)
    touched = (len(future_facts(hit.outcomes).touched) + len(future_facts(calm.outcomes).touched)) / 2
    assert (risk.p_collision, risk.rejected, risk.touched) == (0.5, 1, touched)
    assert risk.p_major == (is_major(future_facts(hit.outcomes)) + is_major(future_facts(calm.outcomes))) / 2
    none = Risk(2, stored_plan(hit), rollouts[2:])
    assert math.isnan(none.p_collision) and safest([none]) is None and safest([none, risk]) is risk
    best = foresight.safest
    assert best is not None and best.key == min(r.key for r in foresight.candidates)


def test_the_command_prints_a_table_and_writes_json(tiny_data, tmp_path):
    k = _test_episode(tiny_data)
    out = tmp_path / "foresee.json"
    done = _cli("foresee", str(tiny_data), "--episode", str(k), "--candidates", "3", "--rollouts", "1",
                "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert f"episode {k}: 3 candidates and the stored plan, 1 noisy rollouts each" in done.stdout
    assert "safest: candidate" in done.stdout and "    stored " in done.stdout
    doc = json.loads(out.read_text())
    assert doc["episode"] == k and [c["candidate"] for c in doc["candidates"]] == [1, 2, 3]
    keys = {c["candidate"]: (c["p_collision"], c["p_major"], c["touched"], c["candidate"]) for c in doc["candidates"]
            if c["rollouts"]}
    assert doc["safest"] == min(keys.values())[3] and doc["stored"]["candidate"] == 0


def test_bad_requests_are_one_clear_line(tiny_data, tmp_path):
    k = str(_test_episode(tiny_data))
    for args, message in [([], "needs --episode K"), (["--episode", k, "--pairs", "cam"], "not both"),
                          (["--episode", k, "--candidates", "0"], "1 to 1024"),
                          (["--episode", k, "--rollouts", "0"], "1 to 256"), (["--episode", "999"], "out of range"),
                          (["--episode", k, "--out", str(tmp_path / "no" / "f.json")], "does not exist"),
                          (["--pairs", "nope"], "no such split part"), (["--pairs", "cam/test", "--rollouts", "2"],
                                                                        "takes no --out")]:
        done = _cli("foresee", str(tiny_data), *args)
        assert done.returncode == 2 and message in done.stderr and done.stderr.count("\n") == 1, (args, done.stderr)


# ---- minimal pairs -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pairs_data(tiny_data, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """A copy of the tiny dataset (the pairs file goes into its futures folder) and the command's result."""
    data = tmp_path_factory.mktemp("pairs") / "data"
    shutil.copytree(tiny_data, data)
    return data, _cli("foresee", str(data), "--pairs", "cam/test")


def test_minimal_pairs_are_near_placements_of_one_scene_with_other_futures(pairs_data):
    data_dir, done = pairs_data
    assert done.returncode == 0, done.stderr
    path = pairs_path(data_dir, "cam", "test")
    doc = json.loads(path.read_text())
    data = DatasetDir(data_dir)
    assert doc["dataset_sha256"] == data.content_sha256() and doc["command"].startswith("bila-sim foresee")
    pairs = read_pairs(path)
    assert pairs and len(pairs) == len(doc["pairs"]) and f"{len(pairs)} minimal pairs" in done.stdout
    test = set(data.splits()["cam"]["test"])
    for pair in pairs:
        assert pair.episode in test and pair.distance <= MAX_DISTANCE and pair.a.facts.key != pair.b.facts.key
        assert sorted([pair.a.rollout == 0, pair.b.rollout == 0]) == [False, True]
        futures = data.futures(pair.episode)
        for member in (pair.a, pair.b):
            assert member.facts == future_facts(futures.rollouts[member.rollout].outcomes)
    assert len({(p.episode, p.a.facts.key, p.b.facts.key) for p in pairs}) == len(pairs)
    rates = doc["base_rates"]
    ordered = sum(p.riskier is not None for p in pairs)
    assert rates["chance"]["all"] == {"pairs": ordered, "score": 0.5 if ordered else None}
    assert rates["placement mode"]["all"]["score"] == rates["chance"]["all"]["score"]  # one mode per scene
    assert set(rates) == {"chance", "placement mode", "policy attention"}


def test_the_scorer_credits_the_riskier_member(pairs_data):
    pairs = read_pairs(pairs_path(pairs_data[0], "cam", "test"))

    def oracle(pair, member) -> float:
        return float(np.dot(severity(member.facts), [1e6, 1e4, 1e2, 1]))

    ordered = [p for p in pairs if p.riskier is not None]
    scores = score_pairs(pairs, oracle)
    assert scores["all"] == {"pairs": len(ordered), "score": 1.0 if ordered else None}
    assert score_pairs(pairs, lambda pair, member: -oracle(pair, member))["all"]["score"] == (0.0 if ordered else None)
    assert sum(scores[d]["pairs"] for d in ("collision", "major", "touched", "consequences")) == len(ordered)


def test_a_noisy_member_executed_exactly_has_its_future(pairs_data):
    data = DatasetDir(pairs_data[0])
    pair = read_pairs(pairs_path(data.path, "cam", "test"))[0]
    member = pair.a if pair.a.rollout else pair.b
    scene, record, config, _ = rebuild(data, pair.episode)
    try:
        plan = dataclasses.replace(stored_plan(record), position=np.array(member.position), yaw=member.yaw)
        result = act(scene, plan, dataclasses.replace(config.motion, release_height=member.release_height))
    finally:
        scene.close()
    assert future_facts(result.outcomes) == member.facts


# ---- the closed-loop benchmark -------------------------------------------------------------------------


@pytest.mark.slow
def test_the_closed_loop_benchmark_runs_at_small_size(tiny_cam, tmp_path):
    out = tmp_path / "closed-loop.md"
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "closed_loop.py"), "--cam", str(tiny_cam),
                           "--scenes", "2", "--candidates", "3", "--rollouts", "1", "--judge", "1", "--workers", "1",
                           "--out", str(out)], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert "on the same 2 scenes" in text and "benchmarks/closed_loop.py --cam" in text
    assert all(f"| {label} |" in text for label in ("foresee: the safest candidate by simulation",
                                                     "random candidate (reference)"))
