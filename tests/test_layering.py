"""The layering rules: import-linter's contracts hold, and ``import bila_sim`` stays light.

bila_sim is usable without the ``model`` extra: importing it must not pull in
torch, matplotlib (pictures import it when they are drawn) or bila_model (the
CAM attention provider is found through an entry point and loaded only when a
configuration asks for it), and must not start a GL context (rendering starts
on the first `Scene.observe`).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"


def _has_importlinter_config() -> bool:
    text = PYPROJECT.read_text(encoding="utf-8")
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10: no TOML parser in the standard library
        return re.search(r"^\[tool\.importlinter\]", text, re.MULTILINE) is not None
    return "importlinter" in tomllib.loads(text).get("tool", {})


def test_import_linter_contracts_hold():
    if not _has_importlinter_config():
        pytest.skip("pyproject.toml has no [tool.importlinter] section yet: no layering contracts to check")
    lint_imports = Path(sys.executable).parent / "lint-imports"
    assert lint_imports.exists(), f"{lint_imports} is missing: install the dev extra (pip install -e '.[dev]')"
    done = subprocess.run([str(lint_imports), "--no-cache", "--no-logo"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert re.search(r"Contracts: [1-9]\d* kept, 0 broken", done.stdout), done.stdout


SPY = """
import json, sys
import mujoco

created = []


class CountingGLContext(mujoco.GLContext):
    def __init__(self, *args, **kwargs):
        created.append(args)
        super().__init__(*args, **kwargs)


mujoco.GLContext = CountingGLContext  # every GL context bila_sim makes goes through mujoco.GLContext
"""


def _run(code: str) -> dict:
    done = subprocess.run([sys.executable, "-c", SPY + code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MUJOCO_GL": "egl"})
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


HEAVY = {"torch", "matplotlib", "trimesh", "av", "scipy", "bila_model"}
"""What ``import bila_sim`` must not load: torch and bila_model (the layering), and the packages that
only some commands need (matplotlib for sheets, trimesh and scipy for the bake, av for clips)."""


def test_import_bila_sim_imports_nothing_heavy_and_starts_no_gl():
    state = _run(f"""
import bila_sim
from bila_sim.world import render


def heavy():
    return sorted({{m.split(".")[0] for m in sys.modules}} & {HEAVY!r})

after_import = {{"heavy": heavy(), "contexts": len(created), "has_gl_context": render.has_gl_context()}}
bila_sim.make_scene(0).observe()  # the spy is live: the first observation makes the one context
print(json.dumps({{"after_import": after_import, "contexts_after_observe": len(created),
                  "has_gl_context_after_observe": render.has_gl_context(), "heavy_after_observe": heavy()}}))
""")
    assert state["after_import"] == {"heavy": [], "contexts": 0, "has_gl_context": False}
    assert state["contexts_after_observe"] == 1 and state["has_gl_context_after_observe"]
    assert state["heavy_after_observe"] == [], "building and rendering a scene needs no mesh library"
