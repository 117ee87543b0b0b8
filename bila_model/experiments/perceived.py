"""Perceived identities: obstacle names read from the image, for the base rates that must not read them from
the segmentation ids.

The overlap rule of the base rates finds the obstacle under the planned placement by the
segmentation mask; today's row then names it by its segmentation id, which is the true name, while
every model has to recognise what it sees. Its perceived twin names the same region by one of:

* `CropClassifier`: a small CNN trained by the base-rates command itself, on CPU, deterministically
  (torch's generator seeded inside `torch.random.fork_rng`, the order of the crops drawn from a
  `numpy.random.Generator`), on every visible obstacle of the pipeline's training episodes: the
  crop of its pixel box from the head camera's RGB, made square and grown by `CROP_PAD`, resized to
  `CROP` px, with the instance's mask as a fourth channel (`obstacle_crop`). The mask says where the
  region is, which the rule already reads; its label is the catalogue name, which only the
  training episodes give. It knows only the types of its training episodes (an unseen type is
  always misnamed, as it is for the models);
* `cam_type_names`: the type head of a trained supervised CAM (`bila_model.models.cam`), read at
  the obstacle's slot, when the base rates are given a CAM run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from tqdm import tqdm

from bila_model.inputs import OBSTACLE_TYPES, image_tensors, load_arrays
from bila_model.runs import load_cam
from bila_sim import ConfigError, DatasetDir

CROP = 32
CROP_PAD = 0.15
"""Each side of a crop's square grows by this share of the box's longer side (some context around it)."""
EPOCHS, BATCH, LEARNING_RATE, SEED = 10, 128, 2e-3, 0
CROP_FIELDS = ("rgb", "segmentation", "instances")
"""What a crop is cut from: the RGB, the mask of the instance, its pixel box."""


def obstacle_crop(rgb: np.ndarray, segmentation: np.ndarray, instance: int,
                  box: tuple[float, float, float, float]) -> np.ndarray:
    """(4, `CROP`, `CROP`) uint8: RGB and the instance's mask (255 on it) in the square around its box
    (x1, y1, x2, y2), padded with zeros where the square leaves the image."""
    x1, y1, x2, y2 = box
    side = max(x2 - x1, y2 - y1) * (1 + 2 * CROP_PAD) + 1
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    left, top = int(np.floor(cx - side / 2)), int(np.floor(cy - side / 2))
    size = int(np.ceil(side))
    image = np.concatenate([rgb, (segmentation == instance)[..., None].astype(np.uint8) * 255], axis=-1)
    canvas = np.zeros((size, size, 4), np.uint8)
    h, w = segmentation.shape
    sx, sy = max(left, 0), max(top, 0)
    ex, ey = min(left + size, w), min(top + size, h)
    canvas[sy - top:ey - top, sx - left:ex - left] = image[sy:ey, sx:ex]
    return cv2.resize(canvas, (CROP, CROP), interpolation=cv2.INTER_AREA).transpose(2, 0, 1).copy()


@dataclass
class Crops:
    """Crops of obstacles: the images (N, 4, CROP, CROP) uint8, their episodes, instance ids and true names."""

    images: np.ndarray
    episodes: np.ndarray
    instances: np.ndarray
    names: list[str]


def read_crops(data_dir: str | Path, episodes: Mapping[int, Sequence[int] | None], progress: bool = True,
               desc: str = "obstacle crops") -> Crops:
    """The crops of the obstacles ``episodes[k]`` (instance ids; None: every visible obstacle) of each episode
    ``k``; an obstacle without a pixel box (not visible) has no crop."""
    data = DatasetDir(data_dir)
    images, index, ids, names = [], [], [], []
    bar = tqdm(total=len(episodes), unit="ep", desc=desc, disable=not progress)
    for k, fields in data.read_episodes(episodes, CROP_FIELDS):
        wanted = episodes[k]
        for inst in fields["instances"]:
            if inst.role == "obstacle" and inst.box is not None and (wanted is None or inst.id in wanted):
                images.append(obstacle_crop(fields["rgb"], fields["segmentation"], inst.id, inst.box))
                index.append(k)
                ids.append(inst.id)
                names.append(inst.name)
        bar.update(1)
    bar.close()
    empty = np.zeros((0, 4, CROP, CROP), np.uint8)
    return Crops(np.stack(images) if images else empty, np.array(index, np.int64), np.array(ids, np.int64), names)


class CropClassifier(nn.Module):
    """Crop -> catalogue type: three conv stages (16, 32, 64 channels, each halving the size), pooled."""

    def __init__(self, types: Sequence[str]) -> None:
        super().__init__()
        self.types = tuple(types)
        layers: list[nn.Module] = []
        for cin, cout in ((4, 16), (16, 32), (32, 64)):
            layers += [nn.Conv2d(cin, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                       nn.MaxPool2d(2)]
        self.net = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(64, len(types)))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net(images.float() / 255.0)

    @torch.no_grad()
    def names(self, images: np.ndarray) -> list[str]:
        """The most likely type of each crop (N, 4, CROP, CROP) uint8."""
        self.eval()
        out: list[str] = []
        for start in range(0, len(images), 512):
            logits = self(torch.from_numpy(images[start:start + 512]))
            out += [self.types[i] for i in logits.argmax(-1).tolist()]
        return out


def train_classifier(crops: Crops, seed: int = SEED, epochs: int = EPOCHS, progress: bool = True) -> CropClassifier:
    """A `CropClassifier` over the types of ``crops``, trained with Adam and cross-entropy, each batch's
    crops flipped left-right at random; the same crops and seed give the same weights on one machine."""
    types = sorted(set(crops.names))
    if len(types) < 2:
        raise ConfigError(f"the crop classifier needs obstacles of at least 2 types to learn from, found {types}; "
                          "make a bigger dataset")
    labels = torch.tensor([types.index(n) for n in crops.names])
    rng = np.random.default_rng(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = CropClassifier(types)
        optimizer = torch.optim.Adam(model.parameters(), lr=LEARNING_RATE)
        for _ in tqdm(range(epochs), unit="epoch", desc="crop classifier", disable=not progress):
            model.train()
            for batch in np.array_split(rng.permutation(len(labels)), max(1, len(labels) // BATCH)):
                images = crops.images[batch]
                flip = rng.random(len(batch)) < 0.5
                images = np.where(flip[:, None, None, None], images[..., ::-1], images)
                loss = F.cross_entropy(model(torch.from_numpy(np.ascontiguousarray(images))), labels[batch])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
    return model.eval()


@torch.no_grad()
def cam_type_names(cam_run: str | Path, data_dir: str | Path, wanted: Mapping[int, int]) -> dict[int, str | None]:
    """The type head's most likely catalogue name of obstacle ``wanted[k]`` of each episode ``k`` (None where
    the CAM has no slot for it: an obstacle without a box or beyond its `bila_model.inputs.MAX_OBSTACLES`)."""
    model, config = load_cam(cam_run)
    if not model.config.supervised:
        raise ConfigError(f"{cam_run} is a {config['cam']['mode']!r} CAM, which has no type head; give a supervised "
                          "CAM run")
    episodes = sorted(wanted)
    arrays = load_arrays(data_dir, episodes, progress=False)
    out: dict[int, str | None] = {}
    for start in range(0, len(episodes), 64):
        chunk = episodes[start:start + 64]
        rows = arrays.rows(chunk)
        types = model(image_tensors(arrays, rows)).type_logit.argmax(-1).numpy()
        for j, k in enumerate(chunk):
            slots = np.flatnonzero(arrays.box_mask[rows[j]] & (arrays.obstacle_ids[rows[j]] == wanted[k]))
            out[k] = OBSTACLE_TYPES[int(types[j, slots[0]])] if len(slots) else None
    return out
