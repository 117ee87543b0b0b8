"""Export a bila dataset folder for other tools (``bila-sim export DIR --format hf|lerobot --out OUT``).

This module is the dispatcher (`export`) and the ``hf`` writer; ``lerobot`` (a LeRobotDataset v3.0 folder of
the placements re-simulated) is written by `bila_sim.data.export_lerobot`.

``hf``: a Hugging Face ``datasets`` folder in the Hub's parquet layout. Each split of
splits.json (``caption``, ``cam``, ``unseen_room``, ``unseen_objects``) is a configuration,
a subfolder of parquet files ``{train,validation,test}-NNNNN-of-NNNNN.parquet`` (bila's
``val`` part is the ``validation`` split, as ``datasets`` names it); ``README.md`` declares
the configurations, so both of these open it::

    datasets.load_dataset("parquet", data_dir="OUT/caption")   # one configuration
    datasets.load_dataset("OUT", "caption")                     # by name, from README.md

Columns: the images as ``Image`` features (PNG: rgb, target_rgb, segmentation,
placement_map, attention x255; depth_mm and target_depth_mm as 16-bit PNG in
millimetres, 0 where nothing was hit), the scalars and strings of the schema, the cameras
as 3x3 / 4x4 arrays, the captions (all, with their ``stated`` outcomes and canonical
``facts``, and per language), and the outcome, instance and event lists with the field
names of `bila_sim.Outcome`, `InstanceRecord` and `ContactEvent` (schema 2: evidence and
impulses, each object's head-camera position, board, edge distance and footprint); and the futures
(schema 4, `bila_sim.data.futures`): ``p_collision`` (NaN without futures), ``futures_stable``, the
``probabilities`` of every fact, the ``rollouts`` with their noise and outcomes and the
``hedged_captions`` that say what they make likely (empty without).
``model_xml`` and ``initial_qpos`` (for replays) stay in the bila folder.
``datasets`` is imported only here, when an export runs (an optional dependency).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import cv2
import numpy as np

from bila_sim.data.export_common import ExportReport, caption_rows, check_out, outcome_rows, probability_rows
from bila_sim.data.export_lerobot import export_lerobot
from bila_sim.data.loader import episode_locations
from bila_sim.data.schema import MANIFEST, SCHEMA_VERSION
from bila_sim.data.shards import DatasetDir, DatasetError, EpisodeRecord, ShardReader
from bila_sim.data.splits import PARTS
from bila_sim.episode.futures import Futures
from bila_sim.errors import ConfigError, MissingDependencyError
from bila_sim.facts import is_collision
from bila_sim.files import replacing

FORMATS = ("hf", "lerobot")
"""Export formats ``bila-sim export --format`` knows."""

HF_SPLITS = {"train": "train", "val": "validation", "test": "test"}
"""bila's part names and the split names of the exported folder."""

ROWS_PER_FILE = 500
"""Episodes per parquet file (about 100 MB at 224 px; one file's rows are encoded in memory)."""
ROWS_PER_GROUP = 64
"""Episodes per parquet row group (what a reader decodes at once)."""

_PNG_IMAGES = ("rgb", "target_rgb", "segmentation", "placement_map", "attention")
_DEPTH_IMAGES = {"depth_mm": "depth", "target_depth_mm": "target_depth"}

def export(root: str | Path, out: str | Path, format: str = "hf", splits: list[str] | None = None,
           rows_per_file: int | None = None, workers: int | None = None, limit: int | None = None,
           target_camera: bool = False) -> ExportReport:
    """Export dataset folder ``root`` to a new folder ``out`` in ``format`` (see `FORMATS`).

    ``hf``: ``splits`` limits it to those splits of splits.json (default: all), ``rows_per_file`` episodes per
    parquet file (default `ROWS_PER_FILE`). ``lerobot`` (`export_lerobot`): ``splits`` names at most one split
    (default ``cam``; bila's splits overlap, so a LeRobot folder holds one), re-simulated by ``workers``
    processes, the first ``limit`` episodes of each part, with the hand's camera too if ``target_camera``."""
    if format not in FORMATS:
        raise ConfigError(f"unknown export format {format!r}; valid formats are: {', '.join(FORMATS)}")
    if format == "lerobot":
        if splits is not None and len(set(splits)) > 1:
            raise ConfigError(f"--format lerobot writes one split (bila's splits overlap), not {len(set(splits))}: "
                              "give one --split NAME, and export another split into another folder")
        if rows_per_file is not None:
            raise ConfigError("rows_per_file: only the hf export takes it (a LeRobot folder's files are sized in MB)")
        return export_lerobot(root, out, splits[0] if splits else "cam", workers, limit, target_camera)
    given = [name for name, value in (("--workers", workers), ("--limit", limit), ("--target-camera", target_camera))
             if value is not None and value is not False]
    if given:
        raise ConfigError(f"{', '.join(given)}: only --format lerobot takes these (the hf export re-simulates "
                          "nothing)")
    return export_hf(root, out, splits, ROWS_PER_FILE if rows_per_file is None else rows_per_file)


def _datasets():
    try:
        import datasets
    except ImportError:
        raise MissingDependencyError("the Hugging Face export needs the `datasets` package: "
                                     "pip install 'bila[hf]' (or pip install datasets)") from None
    if not hasattr(datasets, "List"):
        raise MissingDependencyError(f"the Hugging Face export needs datasets 4.0 or newer (this is "
                                     f"{datasets.__version__}): pip install 'bila[hf]'")
    return datasets


def hf_features():
    """The ``datasets.Features`` of an exported episode row."""
    ds = _datasets()
    value, seq = ds.Value, ds.List
    return ds.Features({
        "index": value("int64"), "room": value("string"), "destination": value("string"),
        "target": value("string"), "collision": value("bool"), "n_obstacles": value("uint8"),
        **{name: ds.Image() for name in (*_PNG_IMAGES, *_DEPTH_IMAGES)},
        "placement": seq(value("float64"), length=4), "placement_pixel": seq(value("float32"), length=2),
        "placement_surface": value("uint8"), "placement_score": value("float32"),
        "placement_mode": value("string"),
        "head_intrinsics": ds.Array2D((3, 3), "float32"), "head_extrinsics": ds.Array2D((4, 4), "float32"),
        "target_intrinsics": ds.Array2D((3, 3), "float32"), "target_extrinsics": ds.Array2D((4, 4), "float32"),
        "steps": value("int32"), "release_step": value("int32"), "first_hit_step": value("int32"),
        "captions_en": seq(value("string")), "captions_ja": seq(value("string")),
        "captions": seq({"lang": value("string"), "text": value("string"), "stated": seq(value("int16")),
                         "facts": seq(value("string"))}),
        "outcomes": seq({"kind": value("string"), "subject": value("int16"), "object": value("int16"),
                         "step": value("int32"), "cause": value("int16"), "evidence": value("int16"),
                         "impulse": value("float32"), "speed": value("float32")}),
        "instances": seq({"id": value("uint8"), "name": value("string"), "role": value("string"),
                          "box": seq(value("float32"), length=4), "pixels": value("int32"),
                          "position": seq(value("float32"), length=3), "board": value("int8"),
                          "edge_distance": value("float32"), "footprint": seq(value("float32"), length=3)}),
        "events": seq({"a": value("uint8"), "b": value("uint8"), "onset": value("int32"), "offset": value("int32"),
                       "peak_force": value("float32"), "location": seq(value("float32"), length=3),
                       "impulse": value("float32")}),
        "p_collision": value("float32"), "futures_stable": value("bool"),
        "probabilities": seq({"kind": value("string"), "subject": value("int16"), "object": value("int16"),
                              "p": value("float32")}),
        "rollouts": seq({"rollout": value("int16"), "noise": seq(value("float32"), length=4),
                         "status": value("string"), "collision": value("bool"),
                         "outcomes": seq({"kind": value("string"), "subject": value("int16"),
                                          "object": value("int16"), "step": value("int32"),
                                          "cause": value("int16"), "evidence": value("int16")})}),
        "hedged_captions": seq({"lang": value("string"), "text": value("string"), "stated": seq(value("int16")),
                                "facts": seq(value("string"))}),
    })


def _png(image: np.ndarray) -> dict[str, object]:
    """An image feature's stored form: lossless PNG bytes (RGB, 8- or 16-bit grey)."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image))
    if not ok:  # pragma: no cover - cv2 encodes every uint8 / uint16 array
        raise ConfigError(f"could not encode a {image.dtype} {image.shape} image as PNG")
    return {"bytes": data.tobytes(), "path": None}


def hf_row(reader: ShardReader, row: int, futures: Futures | None = None) -> dict[str, object]:
    """One exported row (images as PNG bytes) of the episode at ``row`` of a shard, with its ``futures``."""
    r: EpisodeRecord = reader.record(row)
    out: dict[str, object] = {
        "index": r.index, "room": r.room, "destination": r.destination, "target": r.target,
        "collision": r.collision, "n_obstacles": r.n_obstacles}
    for name in _PNG_IMAGES:  # as stored: the record's attention is rescaled, so read it raw
        out[name] = _png(reader.file[name][row])
    for name, stored in _DEPTH_IMAGES.items():
        out[name] = _png(reader.file[stored][row])
    out.update({
        "placement": r.placement.tolist(), "placement_pixel": r.placement_pixel.tolist(),
        "placement_surface": r.placement_surface, "placement_score": r.placement_score,
        "placement_mode": r.placement_mode,
        "head_intrinsics": r.head_intrinsics, "head_extrinsics": r.head_extrinsics,
        "target_intrinsics": r.target_intrinsics, "target_extrinsics": r.target_extrinsics,
        "steps": r.steps, "release_step": r.release_step, "first_hit_step": r.first_hit_step,
        "captions_en": r.texts("en"), "captions_ja": r.texts("ja"),
        "captions": caption_rows(r.captions),
        "outcomes": outcome_rows(r.outcomes),
        "instances": [{"id": i.id, "name": i.name, "role": i.role, "box": list(i.box) if i.box else None,
                       "pixels": i.pixels, "position": list(i.position) if i.position else None,
                       "board": i.board, "edge_distance": i.edge_distance,
                       "footprint": list(i.footprint) if i.footprint else None} for i in r.instances],
        "events": [{"a": e.a, "b": e.b, "onset": e.onset, "offset": e.offset, "peak_force": e.peak_force,
                    "location": list(e.location), "impulse": e.impulse} for e in r.events],
        "p_collision": futures.p("collision") if futures else math.nan,
        "futures_stable": futures.stable if futures else False,
        "probabilities": probability_rows(futures),
        "rollouts": [{"rollout": x.index, "noise": x.noise.tolist(), "status": x.status,
                      "collision": is_collision(x.outcomes),
                      "outcomes": [{"kind": o.kind, "subject": o.subject, "object": o.object, "step": o.step,
                                    "cause": o.cause, "evidence": o.evidence} for o in x.outcomes]}
                     for x in (futures.rollouts if futures else ())],
        "hedged_captions": caption_rows(futures.captions if futures else ()),
    })
    return out


def export_hf(root: str | Path, out: str | Path, splits: list[str] | None = None,
              rows_per_file: int = ROWS_PER_FILE) -> ExportReport:
    """Write the Hugging Face folder of dataset ``root`` to ``out`` (which must not exist yet);
    it is written under a temporary name and renamed when complete."""
    ds = _datasets()
    data = DatasetDir(root)
    out = Path(out)
    check_out(out)
    if rows_per_file < 1:
        raise ConfigError(f"rows_per_file={rows_per_file} must be at least 1")
    table = data.splits()
    # The captioning split first: the default configuration of the folder.
    chosen = sorted(table, key=lambda s: s != "caption") if splits is None else list(dict.fromkeys(splits))
    for name in chosen:
        if name not in table:
            raise ConfigError(f"unknown split {name!r}; {data.path} has the splits: {', '.join(sorted(table))}")
    features = hf_features()
    where = episode_locations(data)
    missing = sorted({int(i) for c in chosen for part in table[c].values() for i in part} - set(where))
    if missing:
        raise DatasetError(f"{data.path}: splits.json lists episodes {missing[:5]} that no shard holds; "
                           f"run `bila-sim validate {data.path}` and regenerate the missing shards")
    report = ExportReport(out, "hf")
    readers: dict[str, ShardReader] = {}
    bars = ds.is_progress_bar_enabled()
    ds.disable_progress_bars()  # one bar per parquet file says nothing; the report says what was written
    try:
        with replacing(out) as tmp:
            tmp.mkdir()
            for config in chosen:
                (tmp / config).mkdir()
                report.rows[config] = {}
                for part in PARTS:
                    indices = [int(i) for i in table[config].get(part, [])]
                    split = HF_SPLITS[part]
                    report.rows[config][split] = len(indices)
                    n_files = math.ceil(len(indices) / rows_per_file)  # none for an empty part: `datasets`
                    # refuses a split of no rows, so the configuration simply lacks that split
                    for f in range(n_files):
                        chunk = indices[f * rows_per_file:(f + 1) * rows_per_file]
                        path = tmp / config / f"{split}-{f:05d}-of-{n_files:05d}.parquet"
                        rows = []
                        for index in chunk:
                            file, row = where[index]
                            if file not in readers:
                                readers[file] = ShardReader(data.path / file)
                            rows.append(hf_row(readers[file], row, data.futures(index)))
                        columns = {name: [r[name] for r in rows] for name in features}
                        ds.Dataset.from_dict(columns, features=features).to_parquet(path, batch_size=ROWS_PER_GROUP)
            shutil.copyfile(data.path / MANIFEST, tmp / "bila_manifest.json")
            (tmp / "README.md").write_text(_card(data, chosen, report), encoding="utf-8")
    finally:
        if bars:
            ds.enable_progress_bars()
        for reader in readers.values():
            reader.close()
    return report


def _card(data: DatasetDir, configs: list[str], report: ExportReport) -> str:
    """README.md: the configurations (YAML header the ``datasets`` loader reads) and what they hold."""
    yaml = ["---", "configs:"]
    for config in [c for c in configs if any(report.rows[c].values())]:
        yaml.append(f"- config_name: {config}")
        if config == configs[0]:
            yaml.append("  default: true")
        yaml.append("  data_files:")
        for split, n in report.rows[config].items():
            if n:
                yaml += [f"  - split: {split}", f"    path: {config}/{split}-*.parquet"]
    yaml.append("---")
    m = data.manifest
    counts = "\n".join(f"| `{c}` | " + " | ".join(str(report.rows[c][s]) for s in HF_SPLITS.values()) + " |"
                       for c in configs)
    body = f"""
# bila episodes

Exported by `bila-sim export` from a bila dataset (schema version {SCHEMA_VERSION}, seed {m.get('seed')},
{m.get('episodes')} episodes, {m.get('collisions')} collisions). `bila_manifest.json` is its manifest: the
whole configuration that generated it. Each configuration is one of bila's splits; its `validation` split is
bila's `val` part (a part with no episodes is no split).

| configuration | train | validation | test |
|---|---|---|---|
{counts}

```python
import datasets
caption = datasets.load_dataset("parquet", data_dir="path/to/this/folder/{configs[0]}")
row = caption["train"][0]   # row["rgb"]: a PIL image; row["captions_en"], row["outcomes"], ...
```

Images are PNG; `depth_mm` and `target_depth_mm` are 16-bit, millimetres along the optical axis, 0 where
nothing was hit; `attention` is the policy's map x255. Instance ids (outcome subjects and objects,
segmentation labels): 0 room, 1 destination, 2 hand, 3 forearm, 4 target, 5 and up the obstacles.
"""
    return "\n".join(yaml) + "\n" + body
