"""Closed loop: how often each placement policy collides, on the same scenes, judged by simulation.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/closed_loop.py --cam RUN [--scenes 200]
[--candidates 16] [--rollouts 4] [--judge 8] [--workers 2] [--seed 0] [--out results/closed-loop.md]``

Scene ``k`` is the scene of episode ``k`` of a dataset of base seed ``--seed`` made with the default
configuration (``sample_scene(episode_rng(seed, k))``); the first ``--scenes`` scenes that can be made
(and hold a usable board) are used. In each, the policy draws ``--candidates`` candidate placements
with foresight's keyed generators (`bila_sim.episode.foresee.draw_candidates`), and every policy picks one
of the *same* candidates:

* **geometric, safe mode**: the policy's own rule (`PlacementPolicy.choose` with ``risk_mix`` 0: a
  softmax at its temperature over minus the mean attention over each footprint) on the geometric
  attention map, which reads the true segmentation and the depth;
* **CAM-guided, safe mode**: the same rule on the trained CAM's map (the ``cam`` attention provider
  of bila_model, which reads the RGB-D and the segmentation, not the simulator);
* **foresee**: the candidate of least risk after ``--rollouts`` noisy rollouts of each
  (`bila_sim.episode.foresee.safest`: p(collision), then p(an obstacle tips over, falls off or rolls),
  then the obstacles touched): it reads the simulator itself, the privileged upper reference;
* **random candidate**: one of the candidates uniformly (what choosing adds over drawing).

Each chosen placement is then judged by its nominal execution (no noise) and by ``--judge`` noisy
rollouts whose draws (`judge_noise`) are independent of foresee's and the same for every policy of a
scene, so that foresee is not judged on the rollouts it chose by. A rate is over the scenes (the
noisy ones: each scene's share of its accepted rollouts, averaged), with a 95 % interval (1.96 standard
errors). Everything random is keyed by the seed and the scene, so the workers change nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from functools import lru_cache
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bila_sim.config import AttentionOptions, GeneratorConfig, load_config  # noqa: E402
from bila_sim.data import pool  # noqa: E402
from bila_sim.data.generate import episode_rng  # noqa: E402
from bila_sim.data.run_outputs import read_run_config  # noqa: E402
from bila_sim.data.shards import DatasetDir  # noqa: E402
from bila_sim.episode.foresee import candidate_noise, draw_candidates, is_major, safest, simulate  # noqa: E402
from bila_sim.episode.futures import FuturesOptions, draw_noise, future_facts, run_rollout  # noqa: E402
from bila_sim.episode.policy import GeometricAttention, make_attention  # noqa: E402
from bila_sim.errors import BilaError, SceneSamplingError  # noqa: E402
from bila_sim.files import write_text  # noqa: E402
from bila_sim.world.scene import sample_scene  # noqa: E402

POLICIES = {"geometric": "geometric attention, safe mode (risk_mix 0)",
            "cam": "CAM-guided attention, safe mode (risk_mix 0)",
            "foresee": "foresee: the safest candidate by simulation",
            "random": "random candidate (reference)"}
READS = {"geometric": "true segmentation + depth", "cam": "RGB-D + segmentation through the CAM",
         "foresee": "the simulator (privileged)", "random": "nothing"}
CLOSED_LOOP_KEY = 29_088
"""Middle spawn key of the policies' choices and of the judging rollouts."""
CHOICE, JUDGE = 0, 1


def choice_rng(seed: int, index: int, policy: int) -> np.random.Generator:
    """The generator of policy ``policy``'s choice in scene ``index``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, CLOSED_LOOP_KEY, CHOICE, policy)))


def judge_noise(seed: int, index: int, rollout: int, options: FuturesOptions) -> np.ndarray:
    """The noise of judging rollout ``rollout`` (1 to J) of scene ``index``, the same for every policy."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, CLOSED_LOOP_KEY, JUDGE, rollout)))
    return draw_noise(rng, options)


@dataclass(frozen=True)
class Job:
    seed: int
    index: int
    config: str | None
    cam_run: str
    candidates: int
    rollouts: int
    judge: int


@lru_cache(maxsize=1)
def _cam(run: str):
    """The CAM attention provider, loaded once per worker process."""
    return make_attention("cam", AttentionOptions(provider="cam", cam_run=run))


def _judged(scene, plan, motion, seed: int, index: int, judge: int, options: FuturesOptions) -> dict:
    """The nominal execution and the judging rollouts of one plan: (accepted, collision, major, touched) each."""
    def facts(rollout) -> list:
        if not rollout.ok:
            return [False, False, False, 0]
        f = future_facts(rollout.outcomes)
        return [True, f.collision, is_major(f), len(f.touched)]

    nominal = run_rollout(scene, plan, motion, 0, np.zeros(4))
    noisy = [run_rollout(scene, plan, motion, r, judge_noise(seed, index, r, options)) for r in range(1, judge + 1)]
    for _ in noisy + [nominal]:
        pool.tick(1)
    return {"nominal": facts(nominal), "noisy": [facts(r) for r in noisy]}


def scene_result(job: Job) -> dict | None:
    """What every policy chose in scene ``job.index`` and how each choice came out; None if the scene (or a
    usable board in it) cannot be made."""
    config = load_config(job.config) if job.config else GeneratorConfig()
    try:
        scene = sample_scene(episode_rng(job.seed, job.index), config.scene)
    except SceneSamplingError:
        return None
    try:
        obs = scene.observe()
        cam = obs.head_camera
        try:
            found = draw_candidates(config.policy, scene, job.seed, job.index, job.candidates)
        except SceneSamplingError:
            return None
        safe = replace(config.policy, risk_mix=0.0)
        maps = {"geometric": GeometricAttention(sigma=config.attention.sigma)(scene, obs), "cam": _cam(job.cam_run)(
            scene, obs)}
        choice, scores = {}, {}
        for n, (name, attention) in enumerate(maps.items()):
            s = found.scores(np.clip(attention, 0.0, 1.0).astype(np.float32), cam)
            choice[name], _ = safe.choose(s, choice_rng(job.seed, job.index, n))
            scores[name] = float(s[choice[name]])
        shape = obs.segmentation.shape
        plans = [found.plan(i, cam, 0.0, "low", scene.target.size, shape) for i in range(len(found))]
        risks = [simulate(scene, c + 1, plan, config.motion,
                          [candidate_noise(job.seed, job.index, c + 1, r, config.futures)
                           for r in range(1, job.rollouts + 1)], lambda: pool.tick(1))
                 for c, plan in enumerate(plans)]
        best = safest(risks)
        choice["foresee"] = best.candidate - 1 if best is not None else choice["geometric"]
        choice["random"] = int(choice_rng(job.seed, job.index, len(maps)).integers(len(found)))
        judged = {i: _judged(scene, plans[i], config.motion, job.seed, job.index, job.judge, config.futures)
                  for i in sorted(set(choice.values()))}
    finally:
        scene.close()
    return {"index": job.index, "destination": scene.destination.name, "choice": choice,
            "foresee_fallback": best is None,
            "foresee_estimate": best.p_collision if best is not None else None,
            "judged": {str(i): v for i, v in judged.items()}}


# ---- the report -------------------------------------------------------------------------------------------


def _rate(values: list[float], scale: float = 100.0) -> tuple[float, float, int]:
    """Mean (times ``scale``: percent by default), the half-width of its 95 % interval, and the count."""
    n = len(values)
    if not n:
        return math.nan, math.nan, 0
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return scale * mean, scale * 1.96 * sd / math.sqrt(n), n


def policy_rates(results: list[dict], policy: str) -> dict[str, tuple[float, float, int]]:
    """Nominal collision and major-consequence rates, and the noisy rollouts' mean p of each and of touching."""
    rows = {"collision": [], "major": [], "p_collision": [], "p_major": [], "touched": []}
    for result in results:
        judged = result["judged"][str(result["choice"][policy])]
        ok, collision, major, _ = judged["nominal"]
        if ok:
            rows["collision"].append(float(collision))
            rows["major"].append(float(major))
        accepted = [r for r in judged["noisy"] if r[0]]
        if accepted:
            rows["p_collision"].append(sum(r[1] for r in accepted) / len(accepted))
            rows["p_major"].append(sum(r[2] for r in accepted) / len(accepted))
            rows["touched"].append(sum(r[3] for r in accepted) / len(accepted))
    return {name: _rate(values, 1.0 if name == "touched" else 100.0) for name, values in rows.items()}


def _cell(rate: tuple[float, float, int], digits: int = 1) -> str:
    mean, half, _ = rate
    return "n/a" if math.isnan(mean) else f"{mean:.{digits}f} ± {half:.{digits}f}"


def cam_lines(run: str) -> list[str]:
    """Which CAM was used and how it was trained, from its run folder (config and test metrics)."""
    config = read_run_config(run)
    options = config.get("train", {})
    lines = [f"- run folder: `{run}` (kind {config.get('kind')!r}, mode {config.get('cam', {}).get('mode', '?')!r})",
             f"- training options: `{json.dumps(options, sort_keys=True)}`"]
    data = config.get("data")
    if data and Path(data, "manifest.json").exists():
        manifest = DatasetDir(data).manifest
        lines.append(f"- trained on `{data}`: {manifest.get('episodes')} episodes ({manifest.get('collisions')} "
                     f"colliding) of base seed {manifest.get('seed')}, split {config.get('split', 'cam')!r}")
    metrics = Path(run, "metrics.json")
    if metrics.exists():
        m = json.loads(metrics.read_text(encoding="utf-8"))
        shown = {k: v for k, v in m.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        lines.append("- its test metrics (metrics.json): "
                     + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items()))
    return lines


def report(results: list[dict], args: argparse.Namespace, skipped: list[int], seconds: float, command: str) -> str:
    """The Markdown file."""
    n = len(results)
    options = (load_config(args.config) if args.config else GeneratorConfig()).futures
    rows = []
    for policy, label in POLICIES.items():
        r = policy_rates(results, policy)
        same = sum(x["choice"][policy] == x["choice"]["foresee"] for x in results)
        rows.append(f"| {label} | {READS[policy]} | {_cell(r['collision'])} | {_cell(r['major'])} | "
                    f"{_cell(r['p_collision'])} | {_cell(r['p_major'])} | {_cell(r['touched'], 2)} | {same} |")
    estimates = [x["foresee_estimate"] for x in results if x["foresee_estimate"] is not None]
    root = Path(__file__).resolve().parents[1]
    revision = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=root).stdout.strip() or "?"
    if subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, cwd=root).stdout.strip():
        revision += " with uncommitted changes"
    fallbacks = sum(x["foresee_fallback"] for x in results)
    destinations = sorted({x["destination"] for x in results})
    return "\n".join([
        f"# Closed loop: collisions of the placement policies on the same {n} scenes", "",
        "Written by `benchmarks/closed_loop.py` (where the setup is described) at git revision "
        f"{revision} on {datetime.now(timezone.utc):%Y-%m-%d}, in {seconds:.0f} s with {args.workers} worker(s), "
        "by:", "", "```bash", command, "```", "",
        f"Scenes: those of episodes {results[0]['index'] if results else '?'} to "
        f"{results[-1]['index'] if results else '?'} of base seed {args.seed} (default configuration"
        f"{'' if not args.config else ' of ' + args.config}; {len(skipped)} index(es) skipped, no usable scene: "
        f"{skipped[:10]}), destinations {', '.join(destinations)}. In each, {args.candidates} candidate placements "
        f"drawn once; every policy picks one of them. Foresee simulates each candidate {args.rollouts} times. Each "
        f"choice is judged by its nominal execution and by {args.judge} noisy rollouts (position sd "
        f"{options.position_sd * 1000:g} mm, yaw sd {options.yaw_sd:g} degrees, release sd "
        f"{options.release_sd * 1000:g} mm), drawn apart from foresee's and shared by the policies.", "",
        "| policy | reads | collision, nominal (%) | major consequence, nominal (%) | p(collision) under noise (%) | "
        "p(major) under noise (%) | obstacles touched under noise | same candidate as foresee |",
        "|---|---|---|---|---|---|---|---|", *rows, "",
        "Major consequence: an obstacle tips over, falls off or rolls. ± is 1.96 standard errors over the scenes. "
        f"Foresee's own estimate of its chosen candidates' p(collision), from the {args.rollouts} rollouts it chose "
        f"by, averages {100 * sum(estimates) / max(len(estimates), 1):.1f} % (against the judged value above: the "
        f"optimism of choosing the minimum of noisy estimates); in {fallbacks} scene(s) no candidate had an "
        "accepted rollout and foresee took the geometric choice.", "",
        "## The CAM", "", *cam_lines(args.cam),
        *(["", f"How it was made: {args.cam_note}"] if args.cam_note else []), ""])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cam", required=True, help="a trained CAM run folder (bila-model train cam)")
    parser.add_argument("--cam-note", help="how the CAM was made (the commands), written into the output")
    parser.add_argument("--scenes", type=int, default=200)
    parser.add_argument("--candidates", type=int, default=16, help="candidate placements per scene")
    parser.add_argument("--rollouts", type=int, default=4, help="foresee's noisy rollouts per candidate")
    parser.add_argument("--judge", type=int, default=8, help="noisy rollouts judging each choice")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", help="generator configuration JSON (default: built-in)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", help="Markdown file to write (default: print it)")
    args = parser.parse_args(argv)
    if min(args.scenes, args.candidates, args.rollouts, args.judge, args.workers) < 1:
        parser.error("--scenes, --candidates, --rollouts, --judge and --workers must be at least 1")
    try:
        read_run_config(args.cam)  # a clear error now rather than in a worker
    except BilaError as error:
        parser.error(str(error))
    start = time.perf_counter()
    results: dict[int, dict] = {}
    skipped: list[int] = []
    upcoming = 0
    while len(results) < args.scenes:  # the first --scenes indices that give a scene
        jobs = [Job(args.seed, k, args.config, str(Path(args.cam).resolve()), args.candidates, args.rollouts,
                    args.judge) for k in range(upcoming, upcoming + args.scenes - len(results))]
        upcoming += len(jobs)
        most = len(jobs) * (args.candidates * args.rollouts + len(POLICIES) * (args.judge + 1))
        for k, value in pool.run_local(_indexed, jobs, args.workers, most, True, "rollout"):
            if value is None:
                skipped.append(k)
            else:
                results[k] = value
    ordered = [results[k] for k in sorted(results)]
    command = "MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/closed_loop.py " + shlex.join(sys.argv[1:])
    text = report(ordered, args, sorted(skipped), time.perf_counter() - start, command)
    if args.out:
        write_text(args.out, text)
        print(f"wrote {args.out}")
    print(text)
    return 0


def _indexed(job: Job) -> tuple[int, dict | None]:
    return job.index, scene_result(job)


if __name__ == "__main__":
    sys.exit(main())
