"""What stopping at rest changes: the same episodes with the whole settle and with the early stop.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/gen_rest.py [--episodes 300]``

`bila_sim.episode.run.act` ends the settling once every object has been at rest
for `REST_SAMPLES` pose samples (``motion.stop_at_rest``, the default); before,
it always simulated the whole ``settle_seconds``. Fewer steps can change what
depends on the last ones: final poses (so changes of state), the contacts at the
end (``lands_on``), and the impulse of a contact that lasts to the end (a target
resting on an obstacle), which decides whether a caption says "hard" or "lightly".
This script generates the same episode attempts (same seed, default
configuration but the option) both ways, in one run, and prints per outcome kind
the counts of each, the share of episodes whose outcomes are identical (kind,
subject, object, step, cause; and also evidence and impulse), the share whose
captions state the same facts, the collision labels that differ, and the action
steps both took. Everything before the action (scene, images, plan) is the same
by construction; the script checks that too (the stored images' digests).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bila_sim.config import GeneratorConfig  # noqa: E402
from bila_sim.data.generate import generate  # noqa: E402
from bila_sim.data.shards import EpisodeRecord, ShardReader  # noqa: E402
from bila_sim.facts import OUTCOME_KINDS  # noqa: E402


def records(folder: Path) -> dict[int, EpisodeRecord]:
    """Every stored episode of a dataset folder, by index."""
    out = {}
    for path in sorted(folder.glob("shard-*.h5")):
        with ShardReader(path) as reader:
            for row in range(len(reader)):
                record = reader.record(row)
                out[record.index] = record
    return out


def made(episodes: int, seed: int, stop_at_rest: bool, folder: Path) -> dict[int, EpisodeRecord]:
    """The episodes of ``episodes`` attempts with the default configuration and ``stop_at_rest``."""
    config = GeneratorConfig()
    config = dataclasses.replace(config, motion=dataclasses.replace(config.motion, stop_at_rest=stop_at_rest))
    generate(folder, episodes, 2, seed, config, progress=False)
    return records(folder)


def _outcomes(record: EpisodeRecord, evidence: bool) -> list[tuple]:
    return [(o.kind, o.subject, o.object, o.step, o.cause) + ((o.evidence, o.impulse) if evidence else ())
            for o in record.outcomes]


def _facts(record: EpisodeRecord) -> list[tuple[str, ...]]:
    return [tuple(c.facts) for c in record.captions]


def _before_action(record: EpisodeRecord) -> tuple:
    """What the action cannot change: the observation, the plan, the settled state."""
    return (record.rgb.tobytes(), record.depth.tobytes(), record.segmentation.tobytes(),
            record.target_rgb.tobytes(), record.placement.tobytes(), record.initial_qpos.tobytes())


def compare(old: dict[int, EpisodeRecord], new: dict[int, EpisodeRecord]) -> list[str]:
    """The comparison's lines (old: the whole settle; new: the early stop)."""
    both = sorted(old.keys() & new.keys())
    n = len(both)
    rows = [f"episodes written: whole settle {len(old)}, stop at rest {len(new)}, both {n} "
            f"(only one of them: {sorted(old.keys() ^ new.keys())})"]
    same_before = sum(_before_action(old[k]) == _before_action(new[k]) for k in both)
    rows.append(f"observation, plan and settled state identical: {same_before} of {n}")
    steps_old = np.array([old[k].steps for k in both])
    steps_new = np.array([new[k].steps for k in both])
    rows.append(f"action steps: mean {steps_old.mean():.0f} -> {steps_new.mean():.0f} "
                f"({1 - steps_new.sum() / steps_old.sum():.0%} fewer; "
                f"{np.mean(steps_new < steps_old):.0%} of the episodes stopped early)")
    counts_old = Counter(o.kind for k in both for o in old[k].outcomes)
    counts_new = Counter(o.kind for k in both for o in new[k].outcomes)
    rows.append("outcomes per kind (whole settle -> stop at rest): " + ", ".join(
        f"{kind} {counts_old[kind]} -> {counts_new[kind]}" for kind in OUTCOME_KINDS))
    same = [k for k in both if _outcomes(old[k], False) == _outcomes(new[k], False)]
    rows.append(f"episodes with identical outcomes (kind, subject, object, step, cause): {len(same)} of {n} "
                f"({len(same) / n:.1%})")
    with_evidence = sum(_outcomes(old[k], True) == _outcomes(new[k], True) for k in both)
    rows.append(f"  ... and the same evidence and impulse: {with_evidence} of {n} ({with_evidence / n:.1%})")
    for k in [k for k in both if _outcomes(old[k], True) != _outcomes(new[k], True)]:
        changed = [(o.kind, o.impulse, p.impulse) for o, p in zip(old[k].outcomes, new[k].outcomes, strict=True)
                   if (o.evidence, o.impulse) != (p.evidence, p.impulse)]
        rows.append(f"  episode {k}: evidence impulse (N s) " + ", ".join(
            f"{kind} {a:.3f} -> {b:.3f}" for kind, a, b in changed) + f" (steps {old[k].steps} -> {new[k].steps})")
    facts = sum(_facts(old[k]) == _facts(new[k]) for k in both)
    rows.append(f"episodes whose captions state identical facts: {facts} of {n} ({facts / n:.1%})")
    labels = [k for k in both if old[k].collision != new[k].collision]
    rows.append(f"collision labels that differ: {len(labels)} of {n} {labels if labels else ''}".rstrip())
    for k in [k for k in both if _outcomes(old[k], False) != _outcomes(new[k], False)][:10]:
        rows.append(f"  episode {k}: {[o[:4] for o in _outcomes(old[k], False)]} -> "
                    f"{[o[:4] for o in _outcomes(new[k], False)]} (steps {old[k].steps} -> {new[k].steps})")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f} at the start", flush=True)
    print(f"{args.episodes} episode attempts, seed {args.seed}, default configuration, 2 workers, "
          "motion.stop_at_rest false (the whole settle, as before) against true")
    with tempfile.TemporaryDirectory() as tmp:
        old = made(args.episodes, args.seed, False, Path(tmp) / "whole")
        new = made(args.episodes, args.seed, True, Path(tmp) / "rest")
    print("\n".join(compare(old, new)))
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
