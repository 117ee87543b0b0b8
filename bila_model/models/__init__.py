"""The captioning models and the collision attention model, and the one table of captioners.

Every captioner shares `encode` / `decode` / `forward` (see `bila_model.models.captioner.CaptionModel`),
so training, the datastore and decoding treat them alike. `CAPTIONERS` says, per method, how it is
built and what it reads and decodes with; every list of methods (the CLI's ``--method`` choices,
which read no CAM, which decode with the datastore) is read off it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from bila_model.models.baselines import RFCM, SAT
from bila_model.models.cam import CamConfig, CollisionAttentionModel
from bila_model.models.captioner import CaptionerConfig, CaptionModel
from bila_model.models.decode import DecodeOptions, generate
from bila_model.models.knn import Datastore, DatastoreBuilder
from bila_model.models.nnfcm import NNFCM
from bila_sim.errors import ConfigError


@dataclass(frozen=True)
class CaptionerSpec:
    """A method of the table: how its model is built, and what it reads and decodes with."""

    build: Callable[[CaptionerConfig], CaptionModel]
    reads_cam: bool = True
    """False: it reads the images themselves (`bila_model.models.visual_tokens.VisualTokens` without a CAM)."""
    datastore: bool = False
    """It decodes with the NNCM's kNN datastore, built after training (`bila_model.models.knn`)."""


CAPTIONERS: dict[str, CaptionerSpec] = {
    "nnfcm": CaptionerSpec(NNFCM, datastore=True),
    "nnfcm-no-nncm": CaptionerSpec(NNFCM),  # NNFCM decoded without its datastore (lambda = 0)
    "nnfcm-no-cam": CaptionerSpec(NNFCM, reads_cam=False, datastore=True),
    "rfcm": CaptionerSpec(RFCM),
    "sat": CaptionerSpec(SAT),
}
"""Captioners: the full model, its two ablations, and the paper's two baselines."""

METHODS = tuple(CAPTIONERS)
"""The ``--method`` choices, the full model first (the default)."""
CAMLESS_METHODS = tuple(name for name, c in CAPTIONERS.items() if not c.reads_cam)
"""Methods that read no CAM: the images themselves."""
KNN_METHODS = tuple(name for name, c in CAPTIONERS.items() if c.datastore)
"""Methods that decode with the NNCM's datastore (``nnfcm-no-nncm`` is NNFCM with lambda = 0)."""


def check_method(method: str) -> None:
    if method not in CAPTIONERS:
        raise ConfigError(f"unknown method {method!r}; valid methods are: {', '.join(METHODS)}")


def build_captioner(method: str, config: CaptionerConfig) -> CaptionModel:
    """The model of ``method`` (`CAPTIONERS`), its visual tokens read from the CAM or from the images
    as its spec says."""
    check_method(method)
    spec = CAPTIONERS[method]
    return spec.build(dataclasses.replace(config, use_cam=spec.reads_cam))


__all__ = ["CAMLESS_METHODS", "CAPTIONERS", "KNN_METHODS", "METHODS", "NNFCM", "RFCM", "SAT", "CamConfig",
           "CaptionModel", "CaptionerConfig", "CaptionerSpec", "CollisionAttentionModel", "Datastore",
           "DatastoreBuilder", "DecodeOptions", "build_captioner", "check_method", "generate"]
