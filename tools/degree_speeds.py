"""How hard the contacts of a dataset are: the distribution the degree words' thresholds are argued from.

Degree words ("hard", "lightly", 強く, 軽く) are said from the jolt an interaction
gives what it touches: `Outcome.speed`, how much faster the touched object moved
within 0.1 s of the contact than before it (`bila_sim.episode.events.struck_speed`).
This prints that speed's percentiles for hits and knocks, and the share of them
the thresholds (`bila_sim.language.grammar.HARD_SPEED`, `LIGHT_SPEED`) call hard
and light, beside the same percentiles of the contacts' impulse, which the words
followed before (and which grows with how long a contact lasts).

    .venv/bin/python tools/degree_speeds.py data/default
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bila_sim.data.shards import DatasetDir, ShardReader
from bila_sim.language.grammar import HARD_SPEED, LIGHT_SPEED

PERCENTILES = (10, 20, 25, 50, 75, 80, 90, 99)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", help="a dataset folder (bila-sim generate)")
    args = parser.parse_args()
    data = DatasetDir(args.dataset)
    speed: dict[str, list[float]] = {"hit": [], "knocks": []}
    impulse: dict[str, list[float]] = {"hit": [], "knocks": []}
    for shard in data.manifest["shards"]:
        with ShardReader(Path(args.dataset) / shard["file"]) as reader:
            for row in range(len(reader)):  # the two tables only: no images decoded
                tables = reader.read(row, ["outcomes", "events"])
                for o in tables["outcomes"]:
                    if o.kind in speed:
                        speed[o.kind].append(o.speed)
                        pair = (min(o.subject, o.object), max(o.subject, o.object))
                        impulse[o.kind].append(max((e.impulse for e in tables["events"] if (e.a, e.b) == pair),
                                                   default=0.0))
    print(f"{len(data.episode_digests())} episodes of {args.dataset}; thresholds: hard >= {HARD_SPEED} m/s, "
          f"light <= {LIGHT_SPEED} m/s")
    print("kind    n      " + " ".join(f"p{p:<6}" for p in PERCENTILES) + " hard   light")
    for kind, values in speed.items():
        v = np.asarray(values)
        if not len(v):
            continue
        cells = " ".join(f"{x:<7.3f}" for x in np.percentile(v, PERCENTILES))
        print(f"{kind:<7} {len(v):<6} {cells} {np.mean(v >= HARD_SPEED):<6.1%} {np.mean(v <= LIGHT_SPEED):.1%}"
              "   (speed change, m/s)")
        cells = " ".join(f"{x:<7.3f}" for x in np.percentile(np.asarray(impulse[kind]), PERCENTILES))
        print(f"{'':<7} {'':<6} {cells}                 (hardest contact's impulse, N s)")


if __name__ == "__main__":
    main()
