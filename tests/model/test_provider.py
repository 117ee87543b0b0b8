"""Attention providers: bila_sim's registry finds the trained CAM through bila_model's entry point, and
loads bila_model (and torch) only when the CAM is asked for."""

import json
import os
import subprocess
import sys
from importlib import metadata

import numpy as np
import pytest

from bila_sim import GeometricAttention, make_scene
from bila_sim.config import AttentionOptions
from bila_sim.episode.policy import ATTENTION_ENTRY_POINTS, attention_providers, make_attention
from bila_sim.errors import ConfigError


def test_the_registry_holds_the_geometric_provider_and_the_cam_entry_point():
    providers = attention_providers()
    assert list(providers) == ["geometric", "cam"]
    entry = providers["cam"]
    assert isinstance(entry, metadata.EntryPoint)  # found, not loaded
    assert entry.group == ATTENTION_ENTRY_POINTS == "bila_sim.attention"
    assert entry.value == "bila_model.provider:cam_attention"
    geometric = make_attention("geometric", AttentionOptions(sigma=0.05))
    assert isinstance(geometric, GeometricAttention) and geometric.sigma == 0.05 and geometric.name == "geometric"


def test_unknown_providers_and_a_cam_without_a_run_are_refused():
    with pytest.raises(ConfigError, match="unknown attention provider 'bogus'; valid providers are: geometric, cam"):
        make_attention("bogus", AttentionOptions())
    with pytest.raises(ConfigError, match="attention.provider='bogus'; valid providers are: geometric, cam"):
        AttentionOptions(provider="bogus")
    with pytest.raises(ConfigError, match="needs attention.cam_run"):
        AttentionOptions(provider="cam")


def test_listing_providers_loads_no_bila_model_and_asking_for_the_cam_does(tiny_cam):
    code = "\n".join([
        "import json, sys",
        "from bila_sim.config import AttentionOptions",
        "from bila_sim.episode.policy import attention_providers, make_attention",
        "names = list(attention_providers())",
        "options = AttentionOptions(provider='cam', cam_run=sys.argv[1])",
        "before = sorted({m.split('.')[0] for m in sys.modules} & {'bila_model', 'torch'})",
        "provider = make_attention('cam', options)",
        "after = sorted({m.split('.')[0] for m in sys.modules} & {'bila_model', 'torch'})",
        "print(json.dumps([names, before, after, type(provider).__module__, provider.name]))",
    ])
    done = subprocess.run([sys.executable, "-c", code, str(tiny_cam)], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MUJOCO_GL": "egl"})
    assert done.returncode == 0, done.stderr
    names, before, after, module, name = json.loads(done.stdout.strip().splitlines()[-1])
    assert names == ["geometric", "cam"] and before == []
    assert after == ["bila_model", "torch"] and module == "bila_model.provider" and name == "cam"


def test_the_cam_provider_maps_a_live_scene(tiny_cam):
    options = AttentionOptions(provider="cam", cam_run=str(tiny_cam))
    provider = options.provider_instance()
    assert type(provider) is type(make_attention("cam", options)) and provider.name == "cam"
    scene = make_scene(5, destination="desk")
    try:
        obs = scene.observe()
        attention = provider(scene, obs)
        geometric = make_attention("geometric", options)(scene, obs)
    finally:
        scene.close()
    assert attention.shape == obs.segmentation.shape == geometric.shape and attention.dtype == np.float32
    assert 0.0 <= attention.min() and attention.max() <= 1.0 and attention.std() > 0
    assert not np.allclose(attention, geometric)
