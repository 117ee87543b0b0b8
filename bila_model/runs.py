"""Run folders: what a finished training run holds, and loading it back.

A run is a folder: ``config.json`` (what it is and how it was made), ``best.pt``
(state dict of the selected epoch), ``last.pt`` (for resuming), ``log.csv``,
``curves.png``, ``history.json`` when training stopped, and for captioners
``vocab.json`` and ``datastore.pt``.

``config.json`` also holds, under ``"runtime"``, one entry per training session (the
first, then each resume): the device, the precision, the number of processes (world
size), the backend and the library versions, and the epoch the session started at.
Those are facts about how the run was made, not what it is: a run may be resumed on
another device or with another number of processes (the result does not depend on
them beyond float noise), so `write_config` leaves ``"runtime"`` (and ``"status"``) out
when it compares a folder's configuration with the one asked for.

Checkpoints hold CPU tensors and are loaded onto the CPU first, so a run trained on a
GPU loads on a machine without one.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from bila_model.models import (
    KNN_METHODS,
    CamConfig,
    CaptionerConfig,
    CaptionModel,
    CollisionAttentionModel,
    Datastore,
    build_captioner,
)
from bila_model.vocab import Vocabulary
from bila_sim import BilaError
from bila_sim.files import replacing, write_text


class RunError(BilaError):
    """A run folder that is missing, of another kind, or inconsistent with the data."""


def read_run(run: str | Path, kind: str) -> dict:
    """The ``config.json`` of a finished run of ``kind`` ("cam" or "captioner")."""
    path = Path(run) / "config.json"
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunError(f"{run} is not a run folder (no config.json); train one with `bila-model train`") from None
    if config.get("kind") != kind:
        raise RunError(f"{run} is a {config.get('kind')!r} run, this needs a {kind!r} run")
    if not (Path(run) / "best.pt").exists():
        raise RunError(f"{run} has no best.pt: its training did not finish one epoch; resume it")
    return config


NOT_COMPARED = ("status", "runtime")
"""Keys of ``config.json`` that a resumed run may change (see the module's docstring)."""


def write_config(run: Path, config: dict) -> None:
    """Write ``run/config.json``; a run folder that holds another configuration is refused.

    The folder's ``"runtime"`` sessions are kept (``config`` does not hold them).
    """
    path = run / "config.json"
    runtime = config.get("runtime", [])
    if path.exists():
        old = json.loads(path.read_text(encoding="utf-8"))
        if ({k: v for k, v in old.items() if k not in NOT_COMPARED}
                != {k: v for k, v in config.items() if k not in NOT_COMPARED}):
            raise RunError(f"{run} holds a run with another configuration; use a new --out folder")
        runtime = old.get("runtime", runtime)
    run.mkdir(parents=True, exist_ok=True)
    config = {**config, "runtime": runtime} if runtime else config
    write_text(path, json.dumps(config, indent=1, sort_keys=True) + "\n")


def record_session(run: Path, session: dict) -> None:
    """Append a training session's runtime facts (device, world size, versions, first epoch) to
    ``config.json``'s ``"runtime"`` list."""
    path = run / "config.json"
    config = json.loads(path.read_text(encoding="utf-8"))
    config["runtime"] = [*config.get("runtime", []), session]
    write_text(path, json.dumps(config, indent=1, sort_keys=True) + "\n")


def save_atomic(obj: object, path: Path) -> None:
    """``torch.save`` through a temporary file (`bila_sim.files.replacing`), so that an interrupted write
    leaves the old file whole; the checkpoint's bytes do not depend on the host or process that wrote it
    (see `replacing`)."""
    with replacing(path) as tmp:
        torch.save(obj, tmp)


def cpu_state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """``module.state_dict()`` on the CPU (the same tensors when they are there already)."""
    return {k: v.detach().cpu() for k, v in module.state_dict().items()}


def load_weights(model: torch.nn.Module, state: dict, source: Path) -> None:
    """``model.load_state_dict(state)``, failing in one actionable line when ``source`` holds the
    weights of another version of the model (a run trained before its architecture changed)."""
    try:
        model.load_state_dict(state)
    except RuntimeError as error:
        reason = str(error).splitlines()[0].rstrip(":. ")
        raise RunError(f"{source} holds {type(model).__name__} weights of another code version ({reason}); "
                         f"move {source.parent} away and train it again") from None


def load_best(model: torch.nn.Module, run: Path) -> None:
    """The run's best epoch into ``model`` (a run made by another code version fails in one line)."""
    load_weights(model, torch.load(run / "best.pt", map_location="cpu", weights_only=True), run / "best.pt")


def load_cam(run: str | Path, device: torch.device | str | None = None) -> tuple[CollisionAttentionModel, dict]:
    """A CAM run's best model in eval mode (on ``device``, default the CPU) and its configuration."""
    config = read_run(run, "cam")
    model = CollisionAttentionModel(CamConfig(**config["cam"]))
    load_best(model, Path(run))
    return model.to(device or "cpu").eval(), config


def load_captioner(run: str | Path, device: torch.device | str | None = None
                   ) -> tuple[CaptionModel, Vocabulary, dict, Datastore | None]:
    """A captioner run's best model in eval mode, vocabulary, configuration and datastore (if it has one),
    the model and the datastore on ``device`` (default the CPU)."""
    config = read_run(run, "captioner")
    vocab = Vocabulary.from_json((Path(run) / "vocab.json").read_text(encoding="utf-8"))
    model = build_captioner(config["method"], CaptionerConfig(**config["model"]))
    load_best(model, Path(run))
    store_path = Path(run) / "datastore.pt"
    store = Datastore.load(store_path) if store_path.exists() else None
    if device is not None and store is not None and torch.device(device) != store.keys.device:
        store = store.to(device)
    return model.to(device or "cpu").eval(), vocab, config, store


def finished_run(run: Path, method: str) -> dict | None:
    """The summary of a finished captioner run (training stopped, datastore built), else None."""
    if not (run / "history.json").exists() or (method in KNN_METHODS and not (run / "datastore.pt").exists()):
        return None
    history = json.loads((run / "history.json").read_text(encoding="utf-8"))
    return {"best_epoch": history["best_epoch"], "best_val": history["best_val"], "stopped": history["stopped"],
            "epochs": len(history["epochs"]), "train_seconds": sum(e["seconds"] for e in history["epochs"])}
