"""Datasets on disk: the schema, shards read back as typed records, generation, splits, checks, replays, cards."""

from bila_sim.data.card import EpisodeSummary, baseline_captions, blind_choice, load_facts, template_caption, write_card
from bila_sim.data.export import ExportReport, export
from bila_sim.data.generate import encode_episode, episode_rng, generate
from bila_sim.data.loader import FIELDS, VARIABLE_FIELDS, EpisodeDataset, collate
from bila_sim.data.ray_backend import check_ray_address
from bila_sim.data.replay import ReplayReport, replay, replay_frames
from bila_sim.data.schema import DEPTH_SCALE, MANIFEST, SCHEMA_VERSION, SPLITS, depth_from_mm, depth_to_mm
from bila_sim.data.shards import DatasetDir, DatasetError, EpisodeRecord, InstanceRecord, ShardReader
from bila_sim.data.splits import PARTS, PIPELINES
from bila_sim.data.validate import validate

__all__ = [
    "DEPTH_SCALE", "MANIFEST", "PARTS", "PIPELINES", "SCHEMA_VERSION", "SPLITS", "DatasetDir", "DatasetError",
    "EpisodeRecord", "InstanceRecord", "ReplayReport", "ShardReader", "depth_from_mm", "depth_to_mm", "encode_episode",
    "episode_rng", "generate", "replay", "replay_frames", "validate", "write_card",
    # loading with other tools (bila_sim/data/loader.py, docs/loading.md)
    "FIELDS", "VARIABLE_FIELDS", "EpisodeDataset", "ExportReport", "collate", "export",
    "check_ray_address",
    # the data card's facts and baseline captions, which bila_model's base rates reuse
    "EpisodeSummary", "baseline_captions", "blind_choice", "load_facts", "template_caption",
]
