"""Write ``tests/sim/same_bits.json``: the content digest of the 48-episode dataset that
``tests/sim/test_same_bits.py`` generates under several BLAS kernels and compares with it.

Usage: ``MUJOCO_GL=egl .venv/bin/python tools/same_bits.py`` after a change that changes what
generation writes (it generates seed 0 with the default configuration and 2 workers, the test's
command, into a temporary folder). The digest leaves out provenance and sharding
(`bila_sim.DatasetDir.content_sha256`), so it holds at any commit that generates the same episodes.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import bila_sim  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "sim" / "same_bits.json"
EPISODES, SEED, WORKERS = 48, 0, 2
"""The dataset the test generates under each back end (it reads these from the reference)."""


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "data"
        bila_sim.generate(out, EPISODES, WORKERS, SEED, bila_sim.GeneratorConfig(), progress=False)
        data = bila_sim.DatasetDir(out)
        reference = {"episodes_attempted": EPISODES, "seed": SEED, "workers": WORKERS,
                     "content_sha256": data.content_sha256(),
                     "episodes": {str(k): v for k, v in data.episode_digests().items()}}
    REFERENCE.write_text(json.dumps(reference, indent=1) + "\n", encoding="ascii")
    print(f"wrote {REFERENCE.relative_to(ROOT)}: {len(reference['episodes'])} episodes, "
          f"content sha256 {reference['content_sha256']}")


if __name__ == "__main__":
    main()
