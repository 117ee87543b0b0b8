"""The captioning models and the collision attention model, and the one factory that builds a captioner.

Every captioner shares `encode` / `decode` / `forward` (see `bila_model.models.nnfcm.CaptionModel`),
so training, the datastore and decoding treat them alike.
"""

from __future__ import annotations

import dataclasses

from bila_model.models.baselines import RFCM, SAT
from bila_model.models.cam import CamConfig, CollisionAttentionModel
from bila_model.models.decode import DecodeOptions, generate
from bila_model.models.knn import Datastore, DatastoreBuilder
from bila_model.models.nnfcm import NNFCM, CaptionerConfig, CaptionModel
from bila_sim.errors import ConfigError

METHODS = ("nnfcm", "nnfcm-no-nncm", "nnfcm-no-cam", "rfcm", "sat")
"""Captioners: the full model, its two ablations, and the paper's two baselines."""


CAMLESS_METHODS = ("nnfcm-no-cam",)
"""Methods that read no CAM: the images themselves (`bila_model.models.nnfcm.VisualTokens`)."""

KNN_METHODS = ("nnfcm", "nnfcm-no-cam")
"""Methods that decode with the NNCM's datastore (``nnfcm-no-nncm`` is NNFCM with lambda = 0)."""


def check_method(method: str) -> None:
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; valid methods are: {', '.join(METHODS)}")


def build_captioner(method: str, config: CaptionerConfig) -> CaptionModel:
    """The model of ``method``: all share `encode` / `decode` / `forward` (see `bila_model.models.baselines`)."""
    check_method(method)
    if method == "rfcm":
        return RFCM(config)
    if method == "sat":
        return SAT(config)
    return NNFCM(dataclasses.replace(config, use_cam=method != "nnfcm-no-cam"))


__all__ = ["CAMLESS_METHODS", "KNN_METHODS", "METHODS", "NNFCM", "RFCM", "SAT", "CamConfig", "CaptionModel",
           "CaptionerConfig", "CollisionAttentionModel", "Datastore", "DatastoreBuilder", "DecodeOptions",
           "build_captioner", "check_method", "generate"]
