"""Datasets on disk: the schema, shards read back as typed records, generation (locally or on Ray),
splits, checks, replays, summaries, loaders and exports, and the run-folder format of captioner runs."""

from bila_sim.data.export import ExportReport, export
from bila_sim.data.export_lerobot import export_lerobot
from bila_sim.data.futures import FuturesSummary, futures
from bila_sim.data.futures_files import FuturesReader
from bila_sim.data.generate import encode_episode, episode_rng, generate
from bila_sim.data.loader import FIELDS, FUTURE_FIELDS, VARIABLE_FIELDS, EpisodeDataset, collate
from bila_sim.data.ray_cluster import check_ray_address, connect_ray
from bila_sim.data.replay import ReplayReport, replay, replay_frames
from bila_sim.data.run_outputs import (
    CamRow,
    Category,
    Metrics,
    Prediction,
    evaluation_names,
    read_cam,
    read_categories,
    read_metrics,
    read_predictions,
    read_run_config,
    write_cam,
    write_categories,
    write_metrics,
    write_predictions,
)
from bila_sim.data.schema import DEPTH_SCALE, MANIFEST, SCHEMA_VERSION, SPLITS, depth_from_mm, depth_to_mm
from bila_sim.data.shards import DatasetDir, DatasetError, EpisodeRecord, InstanceRecord, ShardReader
from bila_sim.data.splits import PARTS, PIPELINES
from bila_sim.data.summary import (
    DatasetFacts,
    EpisodeSummary,
    baseline_captions,
    blind_choice,
    load_facts,
    oracle_captions,
)
from bila_sim.data.validate import validate

__all__ = [
    "DEPTH_SCALE", "MANIFEST", "PARTS", "PIPELINES", "SCHEMA_VERSION", "SPLITS", "DatasetDir", "DatasetError",
    "EpisodeRecord", "InstanceRecord", "ReplayReport", "ShardReader", "depth_from_mm", "depth_to_mm", "encode_episode",
    "episode_rng", "generate", "replay", "replay_frames", "validate",
    # futures under the execution noise (bila_sim/data/futures.py, docs/futures.md)
    "FuturesReader", "FuturesSummary", "futures",
    # loading with other tools (bila_sim/data/loader.py, docs/loading.md)
    "FIELDS", "FUTURE_FIELDS", "VARIABLE_FIELDS", "EpisodeDataset", "ExportReport", "collate", "export",
    "export_lerobot",
    # connecting to Ray (bila_sim/data/ray_cluster.py): generation and the table of bila_model
    "check_ray_address", "connect_ray",
    # the run-folder format (bila_sim/data/run_outputs.py): bila_model writes it, bila-sim browse reads it
    "CamRow", "Category", "Metrics", "Prediction", "evaluation_names", "read_cam", "read_categories",
    "read_metrics", "read_predictions", "read_run_config", "write_cam", "write_categories", "write_metrics",
    "write_predictions",
    # a dataset's summaries and baseline captions (bila_sim/data/summary.py): the data card's, and bila_model's
    # base rates
    "DatasetFacts", "EpisodeSummary", "baseline_captions", "blind_choice", "load_facts", "oracle_captions",
]
