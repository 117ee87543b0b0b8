"""Episodes as model inputs: arrays at the training resolution, and the tensors and batches made of them.

Below the models: what a model is given, never what one computes (what a frozen CAM computes for
the captioners is `bila_model.features`). The models read bila_sim's HDF5 shards as
`bila_sim.EpisodeRecord`s (through `bila_sim.DatasetDir` and `bila_sim.data.ShardReader`). Images are
resized once to `IMAGE_SIZE` (112 px: small CNNs trained from scratch on 2 CPU cores) and kept in memory
as uint8 / float16; the resized arrays of a dataset are cached next to it (``.cache/``), keyed by
the manifest's checksums and the episodes, so a second run does not decode the shards
again; a cache of more episodes serves any subset of them (the CAM's run decodes every
episode, and the captioners' splits and evaluation read its cache, not the shards).

Inputs per episode: destination RGB-D (4 channels: RGB / 255 and depth in metres
/ `DEPTH_RANGE`), the placement map, the target's RGB-D, the pixel boxes of the
obstacles (up to `MAX_OBSTACLES`, with the 7-d box code of the paper), the
collision label, and the reference captions.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from bila_model.vocab import BOS, PAD
from bila_sim import DatasetDir, DatasetError, EpisodeRecord, Outcome, touched_obstacles
from bila_sim.data import ShardReader
from bila_sim.files import is_temporary, replacing, write_text
from bila_sim.language import codes
from bila_sim.world import obstacles as obstacle_catalogue

IMAGE_SIZE = 112
DEPTH_RANGE = 3.0
"""Depth (m) mapped to 1.0; farther is clipped (the destination is within ~1.5 m)."""
CACHE_VERSION = 3
"""Bumped when the cached arrays' layout changes (2: outcomes stored as Outcome tuples;
3: outcomes carry their cause's evidence, schema 2)."""
MAX_OBSTACLES = 12
OBSTACLE_TYPES = tuple(o.name for o in obstacle_catalogue())
"""The catalogue's obstacle types, the classes of the CAM's type head."""
CUES = ("placement_on_pixels", "placement_in_box", "placement_near_box", "visible_area", "depth_gap")
"""Geometric cues of each obstacle (`obstacle_cues`): the share of the planned placement's map on its
visible pixels, inside its box and inside its box grown by half its size on every side; the share of
the image its pixels cover; and how much farther its pixels are than the destination under the
placement's map (metres: the map is the planned box projected into the image, so an obstacle it
covers may stand in front of it or behind it)."""
MAP_GRID = 14
"""Cells per side of the CAM's attention map (its features' resolution, stride 8 at 112 px)."""


def box_code(boxes: np.ndarray, size: int) -> np.ndarray:
    """The paper's 7-d box code {x1, y1, x2, y2, w, h, w*h}, normalised by the image size."""
    b = boxes / size
    w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    return np.column_stack([b, w, h, w * h]).astype(np.float32)


@dataclass
class EpisodeArrays:
    """Model inputs of a set of episodes, stacked in memory (episode order = ``index``)."""

    index: np.ndarray
    rgbd: np.ndarray
    placement: np.ndarray
    target: np.ndarray
    boxes: np.ndarray
    box_mask: np.ndarray
    segmentation: np.ndarray
    obstacle_ids: np.ndarray
    collision: np.ndarray
    captions: dict[int, dict[str, list[str]]]
    outcomes: dict[int, list[Outcome]]
    names: dict[int, dict[int, str]]

    def __len__(self) -> int:
        return len(self.index)

    def rows(self, indices: list[int]) -> np.ndarray:
        """Positions of episode ``indices`` in these arrays."""
        where = {int(k): i for i, k in enumerate(self.index)}
        missing = [k for k in indices if k not in where]
        if missing:
            raise DatasetError(f"episodes {missing[:3]} are not in this dataset's arrays")
        return np.array([where[k] for k in indices], np.int64)


def _resize(image: np.ndarray, size: int, interpolation: int) -> np.ndarray:
    return cv2.resize(image, (size, size), interpolation=interpolation)


def _rgbd(rgb: np.ndarray, depth: np.ndarray, size: int) -> np.ndarray:
    """(4, size, size) uint8: RGB, and depth in metres / `DEPTH_RANGE` (nothing hit counts as far) x 255."""
    metres = np.where(np.isfinite(depth), depth, DEPTH_RANGE).astype(np.float32)
    scaled = np.clip(_resize(metres, size, cv2.INTER_AREA) / DEPTH_RANGE, 0, 1).astype(np.float16)
    colour = _resize(rgb, size, cv2.INTER_AREA).transpose(2, 0, 1)
    # C order: concatenating the transposed colour keeps its channels-last layout, which the cache's
    # round trip does not, and a convolution's numerics (and speed) depend on the layout it is given.
    return np.ascontiguousarray(np.concatenate([colour, (scaled * 255).astype(np.uint8)[None]]))


def episode_inputs(rgb: np.ndarray, depth: np.ndarray, segmentation: np.ndarray, target_rgb: np.ndarray,
                   target_depth: np.ndarray, placement_map: np.ndarray,
                   obstacles: Sequence[tuple[int, tuple[float, float, float, float] | None]],
                   size: int = IMAGE_SIZE) -> dict[str, np.ndarray]:
    """Model inputs of one episode at ``size``: the one preprocessing path, for stored episodes
    (`record_inputs`), the CAM guiding the policy (`bila_model.provider`) and live captioning.

    Depth is in metres (inf where nothing was hit, as both an `Observation` and an
    `EpisodeRecord` hold it); ``obstacles`` are (instance id, pixel box or None) in order.
    """
    scale = size / rgb.shape[0]
    boxes = np.zeros((MAX_OBSTACLES, 4), np.float32)
    mask = np.zeros(MAX_OBSTACLES, bool)
    ids = np.zeros(MAX_OBSTACLES, np.uint8)
    for slot, (inst_id, box) in enumerate(obstacles[:MAX_OBSTACLES]):
        if box is not None:
            boxes[slot], mask[slot] = np.asarray(box, np.float32) * scale, True
        ids[slot] = inst_id
    return {
        "rgbd": _rgbd(rgb, depth, size),
        "placement": _resize(placement_map, size, cv2.INTER_AREA)[None],
        "target": _rgbd(target_rgb, target_depth, size),
        "boxes": boxes, "box_mask": mask, "obstacle_ids": ids,
        "segmentation": _resize(segmentation, size, cv2.INTER_NEAREST),
    }


def record_inputs(record: EpisodeRecord, size: int = IMAGE_SIZE) -> dict[str, np.ndarray]:
    """`episode_inputs` of a stored episode."""
    return episode_inputs(record.rgb, record.depth, record.segmentation, record.target_rgb, record.target_depth,
                          record.placement_map, [(i.id, i.box) for i in record.obstacles], size)


def as_arrays(inputs: dict[str, np.ndarray], index: int = 0) -> EpisodeArrays:
    """One episode's inputs (no references, no outcomes) as `EpisodeArrays`, for live captioning."""
    return EpisodeArrays(np.array([index]), *(inputs[k][None] for k in ("rgbd", "placement", "target", "boxes",
                                                                       "box_mask", "segmentation", "obstacle_ids")),
                         np.array([False]), {index: {lang: [] for lang in codes()}}, {index: []}, {index: {}})


def load_arrays(data_dir: str | Path, indices: list[int] | None = None, size: int = IMAGE_SIZE,
                progress: bool = True, cache: bool = True) -> EpisodeArrays:
    """Model inputs of episodes ``indices`` (default: all), from the cache when it is current
    (``cache=False``: decode without reading or writing it, for a single episode).

    A cache of exactly these episodes is read first; else the smallest current cache that
    holds them all, whose rows are taken in its order (the shards' order, the order a
    decoding of these episodes gives: the same arrays); else they are decoded, and cached.
    """
    data = DatasetDir(data_dir)
    wanted = None if indices is None else set(int(k) for k in indices)
    folder = data.path / ".cache"
    path = folder / f"arrays-{size}-{_cache_key(data, size, wanted)}.npz"
    source = None if not cache else path if path.exists() else _covering_cache(data, size, wanted)
    if source is not None and source.with_suffix(".json").exists():
        arrays, meta = _read_cache(source, wanted if source != path else None)
    else:
        arrays, meta = _decode(data, wanted, size, progress)
        if cache:  # through files of this process's own: processes that decode at once do not clash
            folder.mkdir(exist_ok=True)
            with replacing(path, suffix=".npz") as tmp:  # np.savez appends .npz to a name without it
                np.savez(tmp, **arrays)
            write_text(path.with_suffix(".json"), json.dumps(meta, ensure_ascii=False))
    return EpisodeArrays(
        arrays["index"], arrays["rgbd"], arrays["placement"], arrays["target"], arrays["boxes"],
        arrays["box_mask"], arrays["segmentation"], arrays["obstacle_ids"], arrays["collision"],
        {int(k): v for k, v in meta["captions"].items()},
        {int(k): [Outcome(*o) for o in v] for k, v in meta["outcomes"].items()},
        {int(k): {int(i): n for i, n in v.items()} for k, v in meta["names"].items()})


def _cache_key(data: DatasetDir, size: int, wanted: set[int] | None) -> str:
    """The name of the cache of episodes ``wanted`` (None: all) of this version of the dataset at ``size``."""
    return hashlib.sha256(json.dumps([CACHE_VERSION, data.manifest["splits_sha256"],
                                      [s["sha256"] for s in data.manifest["shards"]], size,
                                      sorted(wanted) if wanted is not None else None]).encode()).hexdigest()[:16]


def _covering_cache(data: DatasetDir, size: int, wanted: set[int] | None) -> Path | None:
    """The smallest cache of this dataset version that holds every episode of ``wanted``, or None.

    A file is current when its name is the key of the episodes it holds (or of all episodes,
    for a cache made without ``indices``): that checks the cache version, the manifest's
    checksums and the size as an exact hit does.
    """
    if wanted is None or not (data.path / ".cache").is_dir():
        return None
    best: tuple[int, Path] | None = None
    for candidate in sorted((data.path / ".cache").glob(f"arrays-{size}-*.npz")):
        if is_temporary(candidate):  # a cache another process is writing
            continue
        with np.load(candidate) as z:  # an npz reads one member at a time: the index alone is cheap
            held = {int(k) for k in z["index"]}
        current = candidate.stem.rsplit("-", 1)[-1] in (_cache_key(data, size, held), _cache_key(data, size, None))
        if current and wanted <= held and (best is None or len(held) < best[0]):
            best = (len(held), candidate)
    return best[1] if best else None


def _read_cache(path: Path, wanted: set[int] | None) -> tuple[dict, dict]:
    """A cache file's arrays and metadata, only the episodes of ``wanted`` (None: all it holds)."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
    if wanted is None:
        return arrays, meta
    rows = np.flatnonzero(np.isin(arrays["index"], sorted(wanted)))
    keep = {str(int(k)) for k in arrays["index"][rows]}
    return ({k: v[rows] for k, v in arrays.items()},
            {part: {k: v for k, v in values.items() if k in keep} for part, values in meta.items()})


def _decode(data: DatasetDir, wanted: set[int] | None, size: int, progress: bool) -> tuple[dict, dict]:
    columns: dict[str, list] = {k: [] for k in ("index", "rgbd", "placement", "target", "boxes", "box_mask",
                                                "segmentation", "obstacle_ids", "collision")}
    meta: dict[str, dict] = {"captions": {}, "outcomes": {}, "names": {}}
    total = data.manifest["episodes"] if wanted is None else len(wanted)
    bar = tqdm(total=total, unit="ep", desc="decoding episodes", disable=not progress)
    for shard in data.manifest["shards"]:
        with ShardReader(data.path / shard["file"]) as reader:
            index = reader.column("index")
            for row in range(len(reader)):
                k = int(index[row])
                if wanted is not None and k not in wanted:
                    continue
                record = reader.record(row)
                for name, value in record_inputs(record, size).items():
                    columns[name].append(value)
                columns["index"].append(k)
                columns["collision"].append(record.collision)
                meta["captions"][k] = {lang: record.texts(lang) for lang in codes()}
                meta["outcomes"][k] = [dataclasses.astuple(o) for o in record.outcomes]
                meta["names"][k] = record.names
                bar.update(1)
    bar.close()
    if wanted is not None and len(columns["index"]) != len(wanted):
        missing = sorted(wanted - set(columns["index"]))[:3]
        raise DatasetError(f"episodes {missing} are not in {data.path}")
    return {k: np.stack(v) if k not in ("index", "collision") else np.array(v) for k, v in columns.items()}, meta


IMAGE_KEYS = ("rgbd", "placement", "target")
"""The uint8 images of a batch, scaled to floats by `scale_images`."""


def obstacle_cues(placement: np.ndarray, segmentation: np.ndarray, depth: np.ndarray, boxes: np.ndarray,
                  box_mask: np.ndarray, obstacle_ids: np.ndarray) -> np.ndarray:
    """`CUES` (N, MAX_OBSTACLES, len(CUES)) float32 of N episodes' placement maps (N, 1, S, S),
    segmentations (N, S, S), depth channels (N, S, S; uint8 as in `_rgbd`), pixel boxes, box masks and
    obstacle ids: what the geometric rule of the base rates reads, and more, given to the CAM's obstacle
    heads as numbers rather than left for a small CNN to rediscover."""
    n, size = len(placement), placement.shape[-1]
    cues = np.zeros((n, MAX_OBSTACLES, len(CUES)), np.float32)
    weight = placement[:, 0].astype(np.float64)
    metres = depth.astype(np.float64) / 255 * DEPTH_RANGE
    total = np.maximum(weight.sum(axis=(1, 2)), 1e-9)
    for i in range(n):
        ids = segmentation[i].ravel()
        per_id = np.bincount(ids, weights=weight[i].ravel(), minlength=256)
        count = np.bincount(ids, minlength=256)
        depth_of = np.bincount(ids, weights=metres[i].ravel(), minlength=256) / np.maximum(count, 1)
        under = float((weight[i] * metres[i]).sum() / total[i]) if weight[i].any() else DEPTH_RANGE
        for slot in np.flatnonzero(box_mask[i]):
            x1, y1, x2, y2 = boxes[i, slot]
            w, h = (x2 - x1) / 2, (y2 - y1) / 2
            inside, near = _pixel_box(x1, y1, x2, y2, size), _pixel_box(x1 - w, y1 - h, x2 + w, y2 + h, size)
            inst = obstacle_ids[i, slot]
            cues[i, slot] = (per_id[inst] / total[i],
                             weight[i, inside[1]:inside[3], inside[0]:inside[2]].sum() / total[i],
                             weight[i, near[1]:near[3], near[0]:near[2]].sum() / total[i],
                             count[inst] / size ** 2, depth_of[inst] - under if count[inst] else 0.0)
    return cues


def _pixel_box(x1: float, y1: float, x2: float, y2: float, size: int) -> np.ndarray:
    """The whole pixels a box (x2, y2 exclusive, maybe at half pixels once scaled) covers, clipped to
    the image: rounding 48.5 down to 48 would leave out the row of the mask that reaches it."""
    return np.clip([math.floor(x1), math.floor(y1), math.ceil(x2), math.ceil(y2)], 0, size).astype(int)


def obstacle_inputs(arrays: EpisodeArrays, rows: np.ndarray) -> dict[str, torch.Tensor]:
    """The obstacles of ``rows``: pixel boxes, box mask, box code and `obstacle_cues` (what the CAM and
    every captioner read of them)."""
    boxes = arrays.boxes[rows]
    return {
        "boxes": torch.from_numpy(boxes),
        "box_mask": torch.from_numpy(arrays.box_mask[rows]),
        "box_code": torch.from_numpy(np.stack([box_code(b, arrays.rgbd.shape[-1]) for b in boxes])),
        "cues": torch.from_numpy(obstacle_cues(arrays.placement[rows], arrays.segmentation[rows],
                                               arrays.rgbd[rows, 3], boxes, arrays.box_mask[rows],
                                               arrays.obstacle_ids[rows])),
    }


def pooled_placement(arrays: EpisodeArrays, rows: np.ndarray) -> np.ndarray:
    """(B, 14, 14) float64 in [0, 1]: the placement maps of ``rows`` averaged over the CAM map's cells."""
    n = arrays.placement.shape[-1] // MAP_GRID
    return arrays.placement[rows, 0].reshape(len(rows), MAP_GRID, n, MAP_GRID, n).mean(axis=(2, 4)) / 255


def image_batch(arrays: EpisodeArrays, rows: np.ndarray) -> dict[str, torch.Tensor]:
    """The CAM's inputs of ``rows`` as stored: uint8 images (see `scale_images`) and `obstacle_inputs`.

    The images are in C order whatever the arrays' layout, so that the same episodes give the
    same bits whether their arrays were just decoded or read from the cache.
    """
    return {
        "rgbd": torch.from_numpy(np.ascontiguousarray(arrays.rgbd[rows])),
        "placement": torch.from_numpy(np.ascontiguousarray(arrays.placement[rows])),
        "target": torch.from_numpy(np.ascontiguousarray(arrays.target[rows])),
        **obstacle_inputs(arrays, rows),
    }


def touched_mask(arrays: EpisodeArrays, row: int, grid: int = MAP_GRID) -> np.ndarray:
    """(grid, grid) float32: the share of each cell covered by the pixels of the obstacles the
    episode's outcomes say were touched (all zeros for a safe episode)."""
    touched = touched_obstacles(arrays.outcomes[int(arrays.index[row])])
    seg = arrays.segmentation[row]
    mask = np.isin(seg, list(touched)).astype(np.float32)
    n = seg.shape[0] // grid
    return mask.reshape(grid, n, grid, n).mean(axis=(1, 3))


def cam_targets(arrays: EpisodeArrays, rows: np.ndarray) -> dict[str, torch.Tensor]:
    """What the CAM is trained towards, for ``rows``: the collision ``label`` (B,), the touched
    obstacles' cover of the map's cells ``mask`` (B, 14, 14), and per obstacle slot whether it is
    ``touched`` (B, K) and its catalogue ``type`` (B, K; -1 where there is no box, or the instance is
    not a catalogue obstacle): the simulator's privileged supervision (`CamConfig.mode`)."""
    touched = np.zeros((len(rows), MAX_OBSTACLES), np.float32)
    kinds = np.full((len(rows), MAX_OBSTACLES), -1, np.int64)
    index = {name: i for i, name in enumerate(OBSTACLE_TYPES)}
    for i, row in enumerate(rows):
        k = int(arrays.index[row])
        hit = touched_obstacles(arrays.outcomes[k])
        for slot in np.flatnonzero(arrays.box_mask[row]):
            inst = int(arrays.obstacle_ids[row, slot])
            touched[i, slot] = inst in hit
            kinds[i, slot] = index.get(arrays.names[k].get(inst, ""), -1)
    return {"label": torch.from_numpy(arrays.collision[rows].astype(np.float32)),
            "mask": torch.from_numpy(np.stack([touched_mask(arrays, r) for r in rows])
                                     if len(rows) else np.zeros((0, MAP_GRID, MAP_GRID), np.float32)),
            "touched": torch.from_numpy(touched), "type": torch.from_numpy(kinds)}


def scale_images(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``batch`` with its uint8 images as floats in [0, 1], on the device they are on (after the move to a
    GPU, which then receives a quarter of the bytes)."""
    return {k: v.float() / 255.0 if k in IMAGE_KEYS and v.dtype == torch.uint8 else v for k, v in batch.items()}


def image_tensors(arrays: EpisodeArrays, rows: np.ndarray, device: torch.device | None = None
                  ) -> dict[str, torch.Tensor]:
    """Float tensors of the image inputs of ``rows`` (scaled to [0, 1]), on ``device`` (default the CPU)."""
    batch = image_batch(arrays, rows)
    if device is not None:
        batch = {k: v.to(device) for k, v in batch.items()}
    return scale_images(batch)


def batches(n: int, batch_size: int, rng: np.random.Generator | None) -> Iterator[np.ndarray]:
    """Row indices of each batch: shuffled by ``rng`` (training) or in order (evaluation)."""
    order = rng.permutation(n) if rng is not None else np.arange(n)
    for start in range(0, n, batch_size):
        yield order[start:start + batch_size]


def limit_indices(indices: list[int], limit: int | None) -> list[int]:
    """The first ``limit`` of ``indices`` (all of them for None): the ``--limit`` of quick runs."""
    return indices if limit is None else indices[:limit]


# ---- what the captioners read -------------------------------------------------------------
def scene_inputs(arrays: EpisodeArrays, rows: np.ndarray) -> dict[str, torch.Tensor]:
    """What every captioner reads of the scene for ``rows``: the placement map pooled to the CAM map's
    grid (float16) and `obstacle_inputs`."""
    return {"placement": torch.from_numpy(pooled_placement(arrays, rows).astype(np.float16)),
            **obstacle_inputs(arrays, rows)}


def pixel_inputs(arrays: EpisodeArrays, rows: np.ndarray) -> dict[str, torch.Tensor]:
    """The images of ``rows`` (uint8), what the "w/o CAM" captioner reads instead of the CAM's outputs:
    destination RGB-D and placement map stacked (B, 5, S, S), and the target's RGB-D."""
    return {"pixels": torch.from_numpy(np.concatenate([arrays.rgbd[rows], arrays.placement[rows]], axis=1)),
            "target_pixels": torch.from_numpy(np.ascontiguousarray(arrays.target[rows]))}


@dataclass
class CaptionData:
    """Everything a captioner needs of one split, in episode order: its inputs (episode-first tensors,
    the keys of `bila_model.models.visual_tokens.VisualTokens`), the references and their token ids."""

    index: list[int]
    inputs: dict[str, torch.Tensor]
    references: list[list[str]]
    tokens: list[list[list[int]]]


def _pad(sequences: list[list[int]]) -> torch.Tensor:
    width = max(len(s) for s in sequences)
    return torch.tensor([s + [PAD] * (width - len(s)) for s in sequences], dtype=torch.long)


def captioner_batch(data: CaptionData, rows: np.ndarray, choice: list[int] | None = None) -> dict[str, torch.Tensor]:
    """A batch of ``rows``: its inputs (float16 ones as float32) and reference ``choice[i]`` of each
    (default the first)."""
    picks = choice or [0] * len(rows)
    batch = {k: v[rows].float() if v.dtype == torch.float16 else v[rows] for k, v in data.inputs.items()}
    batch["tokens"] = _pad([data.tokens[r][c] if data.tokens[r] else [BOS]  # no references: a live scene
                            for r, c in zip(rows, picks, strict=True)])
    return batch
