"""The data contract: the names, dtypes and version of everything a shard stores.

A shard holds the accepted episodes of a contiguous range of episode indices.
Per-episode arrays are stacked along the first axis and chunked one episode per
chunk (gzip level 1 with shuffle); variable-length tables (instances, events,
outcomes, captions) are flat with per-episode ``offset`` arrays, so episode
``k``'s rows are ``offset[k]:offset[k + 1]``. docs/schema.md documents every
dataset and attribute. Readers and writers (`bila_sim.data.shards`) take every
name and dtype from here.

Version 2 added the evidence of causes (event and outcome ``impulse``, outcome
``evidence``), each caption's canonical ``facts`` and the head-camera geometry of
every object (instance ``position``, ``board``, ``edge_distance``), so that a stored
episode can be captioned again. Version 3 added each object's ``footprint`` on its board
(world x, y, yaw), from which "next to" and "between" are said, measured ``edge_distance``
to the real open edge of the furniture, gave each interaction the ``speed`` change of
what it struck (degree words) and chose causes by the strongest contact. Version 4 added
the futures: a ``futures/`` folder beside the shards, one file per shard (`FUTURE_TABLES`),
with every episode's rollouts under the execution noise (`bila_sim.data.futures`). Readers
refuse other versions (`bila_sim.data.shards`).
"""

from __future__ import annotations

import json

import numpy as np

SCHEMA_VERSION = 4
FORMAT = "bila-episodes"
DEPTH_SCALE = 1000.0
"""Depth is stored as uint16 millimetres; 0 means no surface within 65.535 m."""

IMAGES = {
    "rgb": ("uint8", 3), "depth": ("uint16", 0), "segmentation": ("uint8", 0),
    "target_rgb": ("uint8", 3), "target_depth": ("uint16", 0),
    "placement_map": ("uint8", 0), "attention": ("uint8", 0),
}
"""Image datasets: dtype and channel count (0: single channel, shape (N, H, W))."""

SCALARS = {
    "index": "int64", "collision": "bool", "n_obstacles": "uint8", "steps": "int32",
    "release_step": "int32", "first_hit_step": "int32", "placement_score": "float32",
    "placement_surface": "uint8",
}
STRINGS = ("room", "destination", "target", "placement_mode", "model_xml", "sha256")
FIXED = {
    "placement": ("float64", (4,)), "placement_pixel": ("float32", (2,)),
    "head_intrinsics": ("float32", (3, 3)), "head_extrinsics": ("float32", (4, 4)),
    "target_intrinsics": ("float32", (3, 3)), "target_extrinsics": ("float32", (4, 4)),
}
TABLES = {
    "instances": {"id": "uint8", "name": "str", "role": "str", "box": ("float32", (4,)),
                  "pixels": "int32", "position": ("float32", (3,)), "board": "int8",
                  "edge_distance": "float32", "footprint": ("float32", (3,))},
    "events": {"a": "uint8", "b": "uint8", "onset": "int32", "offset_step": "int32",
               "peak_force": "float32", "location": ("float32", (3,)), "impulse": "float32"},
    "outcomes": {"kind": "str", "subject": "int16", "object": "int16", "step": "int32",
                 "cause": "int16", "evidence": "int16", "impulse": "float32", "speed": "float32"},
    "captions": {"lang": "str", "text": "str", "stated": "vlen_int16", "facts": "str_list"},
}
"""Flat tables: column name -> dtype (or (dtype, row shape)); plus an ``offset`` column.

``str_list`` is a tuple of strings stored as one UTF-8 string per row, the JSON array of
them (`encode_str_list`): h5py reads and writes variable-length strings natively, and
JSON keeps any character a fact may hold."""

FUTURES_FORMAT = "bila-futures"
FUTURES = "futures"
"""The folder of the futures files: ``futures/shard-XXXXX.h5`` holds the rollouts of the episodes of
``shard-XXXXX.h5``, in the same rows, and ``futures/manifest.json`` indexes them."""
FUTURE_SCALARS = {"index": "int64", "stable": "bool"}
FUTURE_TABLES = {
    "rollouts": {"rollout": "int16", "noise": ("float32", (4,)), "status": "str", "collision": "bool",
                 "steps": "int32"},
    "outcomes": {"rollout": "int16", "kind": "str", "subject": "int16", "object": "int16", "step": "int32",
                 "cause": "int16", "evidence": "int16"},
    "probabilities": {"kind": "str", "subject": "int16", "object": "int16", "p": "float32"},
    "captions": {"lang": "str", "text": "str", "stated": "vlen_int16", "facts": "str_list"},
}
"""Per episode: its rollouts (0 the nominal plan; ``noise`` = dx, dy in m, dyaw in rad, d release
height in m; ``status`` "ok" or why the physics was rejected), their outcomes (each row naming its
rollout) and the probability of every fact that holds in some noisy rollout
(`bila_sim.episode.futures.PROBABILITY_KINDS`; p(collision) always), and the hedged references that
say what the rollouts make likely (as a shard's ``captions``, with ``band(...)`` facts)."""

MANIFEST = "manifest.json"
SPLITS = "splits.json"


def encode_str_list(values) -> str:
    """A ``str_list`` cell as stored: the JSON array of the strings (non-ASCII kept as is)."""
    return json.dumps(list(values), ensure_ascii=False)


def decode_str_list(stored: str) -> tuple[str, ...]:
    """A stored ``str_list`` cell back as the tuple of strings."""
    return tuple(json.loads(stored))


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """Metric depth as stored: uint16 millimetres; 0 where nothing was hit or beyond 65.535 m."""
    mm = np.where(np.isfinite(depth), np.round(depth * DEPTH_SCALE), 0.0)
    return np.where(mm > 65535, 0, mm).astype(np.uint16)


def depth_from_mm(mm: np.ndarray) -> np.ndarray:
    """Stored depth back in metres (float32); inf where nothing was hit, as a live observation has it."""
    metres = mm.astype(np.float32) / DEPTH_SCALE
    metres[mm == 0] = np.inf
    return metres
