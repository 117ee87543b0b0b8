"""How long ``import bila_sim`` takes, and what it imports.

Run: ``.venv/bin/python benchmarks/import_time.py [--source DIR]``; ``benchmarks/results/import.txt``
holds its output for the commit before the lazy bake (``--source`` of a ``git worktree add /tmp/old
b03e8c7``) and after.

Each repetition is a fresh interpreter (``python -X importtime -c "import bila_sim"``); the
report gives the median wall time of the import with Python's bytecode cache and with bila_sim
compiled at every import (``PYTHONDONTWRITEBYTECODE=1``, set on this machine), the modules with
the largest cumulative import time in the median run, and which heavy packages (trimesh,
matplotlib, torch, av, cv2, scipy) were imported. ``--source`` measures another checkout (e.g.
``git worktree add /tmp/old REV``) with this environment's packages.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("trimesh", "matplotlib", "torch", "av", "cv2", "scipy", "PIL", "h5py", "tqdm")

_PROBE = ("import json, sys, time\n"
          "start = time.perf_counter()\n"
          "import bila_sim\n"
          "took = time.perf_counter() - start\n"
          "print(json.dumps({'seconds': took, 'file': bila_sim.__file__,\n"
          f"                  'heavy': [m for m in {HEAVY!r} if m in sys.modules]}}))\n")


def _once(source: str | None, bytecode: bool) -> tuple[dict, list[tuple[int, str]]]:
    """One fresh interpreter's import: its probe and (cumulative microseconds, module) per import.

    ``bytecode``: with the ``__pycache__`` files Python writes and reuses (a user's machine), or
    with ``PYTHONDONTWRITEBYTECODE=1`` and no cache of bila_sim's own modules, as on a machine that
    sets it (this one does) with an editable install: bila_sim is compiled at every import, the
    installed packages' bytecode (written by pip) is read.
    ``source``: import that checkout's bila_sim; ``-S`` keeps the installed (editable) one out of
    the way, and the environment's site-packages are put on the path by hand.
    """
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["MUJOCO_GL"] = os.environ.get("MUJOCO_GL", "egl")
    if not bytecode:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        for cache in Path(source or ROOT, "bila_sim").rglob("__pycache__"):
            shutil.rmtree(cache)
    flags = ["-X", "importtime"]
    if source:
        flags.append("-S")
        env["PYTHONPATH"] = os.pathsep.join([source, *(p for p in sys.path if p.endswith("site-packages"))])
    done = subprocess.run([sys.executable, *flags, "-c", _PROBE], env=env, capture_output=True, text=True,
                          check=True, cwd=tempfile.gettempdir())  # not the checkout: -c puts the cwd on the path
    modules = []
    for line in done.stderr.splitlines():
        if line.startswith("import time:") and "|" in line and "cumulative" not in line:
            _, cumulative, name = line[len("import time:"):].split("|")
            modules.append((int(cumulative), name.rstrip()))
    return json.loads(done.stdout), modules


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", help="a checkout whose bila_sim to import instead of the installed one")
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    _once(args.source, bytecode=True)  # writes the bytecode cache and warms the file cache
    checkout = args.source or str(ROOT)
    commit = subprocess.run(["git", "-C", checkout, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    print(f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, "
          f"python {sys.version.split()[0]}, bila_sim of commit {commit}")
    for bytecode, label in ((True, "with the bytecode cache"),
                            (False, "compiling bila_sim at each import (PYTHONDONTWRITEBYTECODE=1)")):
        runs = sorted((_once(args.source, bytecode) for _ in range(args.repeats)), key=lambda r: r[0]["seconds"])
        probe, modules = runs[len(runs) // 2]
        seconds = [r[0]["seconds"] for r in runs]
        print(f"import bila_sim ({probe['file']}), {label}: median {statistics.median(seconds):.3f} s over "
              f"{args.repeats} fresh interpreters (min {seconds[0]:.3f} s, max {seconds[-1]:.3f} s)")
        print(f"  heavy packages imported: {', '.join(probe['heavy']) or 'none'}")
        print("  largest cumulative import times in the median run (python -X importtime, microseconds):")
        for cumulative, name in sorted(modules, reverse=True)[:12]:
            print(f"    {cumulative:>9,}  {name.strip()}")


if __name__ == "__main__":
    main()
