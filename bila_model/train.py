"""Training: the loop every model shares, the CAM's training and a captioner's on the frozen CAM.

Why the captioner trains on cached features: the CAM's encoders are trained
once, on every episode, and frozen; their outputs (the destination feature map,
the attention map, the target feature map) are computed once per episode, so a
captioner run only trains the transformer (a table of 25 runs must fit in a
working day on 2 cores).

The loop:

* Adam (learning rate 1e-4, betas 0.9 / 0.999), batch 16, up to 30 epochs: the paper's settings
  (the fused kernel: the same update, fewer small ops on a CPU).
* Early stopping by Prechelt's generalization loss GL(t) = 100 (E_va(t) / E_opt(t) - 1):
  training stops once GL exceeds ``gl_alpha`` (5); the model kept is the one with
  the lowest validation loss (model selection on validation only, never test).
* Every epoch writes ``last.pt`` (model, optimizer, epoch, history and RNG states:
  an interrupted run resumes exactly there), ``best.pt`` (state dict of the best
  epoch), ``log.csv`` and ``curves.png``. Checkpoints are plain state dicts and
  tensors, loaded with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from bila_model.data import (
    IMAGE_SIZE,
    PAD,
    CaptionData,
    Vocabulary,
    batches,
    caption_data,
    captioner_batch,
    image_tensors,
    limit_indices,
    load_arrays,
)
from bila_model.evaluate import cam_metrics
from bila_model.models import (
    KNN_METHODS,
    CamConfig,
    CaptionerConfig,
    CaptionModel,
    CollisionAttentionModel,
    Datastore,
    DatastoreBuilder,
    DecodeOptions,
    build_captioner,
    check_method,
    encode_batch,
)
from bila_model.runs import finished_run, load_best, load_cam, load_weights, write_config
from bila_sim import ConfigError, DatasetDir
from bila_sim.language import tokenize

Batch = dict[str, torch.Tensor]


@dataclass(frozen=True)
class TrainOptions:
    """How any model is trained (the paper's settings; stored in every run's config)."""

    epochs: int = 30  # most epochs; early stopping may end training sooner
    batch_size: int = 16
    lr: float = 1e-4  # Adam's learning rate (betas 0.9, 0.999)
    gl_alpha: float = 5.0  # stop once Prechelt's generalization loss exceeds this (percent)
    seed: int = 0  # seeds torch and the batch order

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0 or self.gl_alpha <= 0:
            raise ConfigError(f"bad training options {self}: epochs, batch size, lr and alpha must be positive")


@dataclass
class History:
    epochs: list[dict] = field(default_factory=list)
    best_epoch: int = -1
    best_val: float = math.inf
    stopped: str = ""


def generalization_loss(val: float, best: float) -> float:
    """Prechelt's GL in percent: how much worse than the best so far this validation loss is."""
    return 100.0 * (val / best - 1.0) if best > 0 and math.isfinite(best) else 0.0


def fit(model: torch.nn.Module, run: Path, options: TrainOptions, n_train: int,
        make_batch: Callable[[np.ndarray, np.random.Generator], Batch],
        loss_of: Callable[[Batch], dict[str, torch.Tensor]], validate: Callable[[], dict[str, float]],
        progress: bool = True) -> History:
    """Train ``model``, resuming from ``run/last.pt`` when it exists.

    ``make_batch(rows, rng)`` builds a batch of training rows, drawing any
    randomness (which reference caption) from ``rng``, whose state the checkpoint
    keeps; ``loss_of(batch)`` returns a dict with "loss" (and any terms to log);
    ``validate()`` returns validation metrics with "loss" (the early-stopping quantity).
    """
    run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(options.seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=options.lr, betas=(0.9, 0.999), fused=True)
    rng = np.random.default_rng(options.seed)
    history = History()
    last = run / "last.pt"
    if last.exists():
        state = torch.load(last, weights_only=True)
        load_weights(model, state["model"], last)
        optimizer.load_state_dict(state["optimizer"])
        history = History(**state["history"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
    while len(history.epochs) < options.epochs and not history.stopped:
        epoch = len(history.epochs)
        model.train()
        start, sums, count = time.perf_counter(), {}, 0
        bar = tqdm(list(batches(n_train, options.batch_size, rng)), desc=f"epoch {epoch + 1}/{options.epochs}",
                   unit="batch", disable=not progress, leave=False)
        for rows in bar:
            terms = loss_of(make_batch(rows, rng))
            optimizer.zero_grad(set_to_none=True)
            terms["loss"].backward()
            optimizer.step()
            for key, value in terms.items():
                sums[key] = sums.get(key, 0.0) + float(value.detach()) * len(rows)
            count += len(rows)
            bar.set_postfix(loss=f"{sums['loss'] / count:.3f}", refresh=False)
        model.eval()
        with torch.no_grad():
            val = validate()
        row = {"epoch": epoch + 1, **{f"train_{k}": v / count for k, v in sums.items()},
               **{f"val_{k}": v for k, v in val.items()}, "seconds": time.perf_counter() - start}
        if val["loss"] < history.best_val:
            history.best_val, history.best_epoch = val["loss"], epoch + 1
            torch.save(model.state_dict(), run / "best.pt")
        row["gl"] = generalization_loss(val["loss"], history.best_val)
        history.epochs.append(row)
        if row["gl"] > options.gl_alpha:
            history.stopped = f"generalization loss {row['gl']:.1f} > {options.gl_alpha} after epoch {epoch + 1}"
        torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "history": asdict(history),
                    "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}, last)
        write_log(run, history)
        if progress:
            tqdm.write(f"epoch {epoch + 1}: " + ", ".join(f"{k} {v:.4f}" for k, v in row.items()
                                                          if k not in ("epoch",)))
    if not history.stopped:
        history.stopped = f"reached {options.epochs} epochs"
    (run / "history.json").write_text(json.dumps(asdict(history), indent=1) + "\n", encoding="utf-8")
    return history


def write_log(run: Path, history: History) -> None:
    """``log.csv`` and ``curves.png`` (training and validation loss per epoch)."""
    keys = sorted({k for row in history.epochs for k in row}, key=lambda k: (k != "epoch", k))
    with open(run / "log.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(history.epochs)
    from matplotlib.figure import Figure  # no pyplot: no global backend, nothing to close

    fig = Figure(figsize=(6, 4), dpi=100)
    ax = fig.add_subplot()
    epochs = [r["epoch"] for r in history.epochs]
    for key in ("train_loss", "val_loss"):
        ax.plot(epochs, [r.get(key, np.nan) for r in history.epochs], marker="o", label=key.replace("_", " "))
    if history.best_epoch > 0:
        ax.axvline(history.best_epoch, color="grey", ls="--", lw=0.8, label=f"best (epoch {history.best_epoch})")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.legend()
    fig.tight_layout()
    fig.savefig(run / "curves.png")


# ---- CAM ---------------------------------------------------------------------------------
def train_cam(data_dir: str | Path, run: str | Path, options: TrainOptions, limit: int | None = None,
              progress: bool = True) -> dict:
    """Train the CAM on the ``cam`` split (every episode); returns its test metrics."""
    run = Path(run)
    splits = DatasetDir(data_dir).splits()["cam"]
    parts = {p: limit_indices(splits[p], limit) for p in ("train", "val", "test")}
    config = {"kind": "cam", "data": str(Path(data_dir).resolve()), "cam": CamConfig().to_dict(),
              "train": asdict(options), "limit": limit, "image_size": IMAGE_SIZE}
    write_config(run, config)
    arrays = load_arrays(data_dir, sorted(set().union(*parts.values())), progress=progress)
    model = CollisionAttentionModel(CamConfig(**config["cam"]))
    rows = {p: arrays.rows(v) for p, v in parts.items()}

    def make_batch(r: np.ndarray, rng: np.random.Generator) -> dict:
        batch = image_tensors(arrays, rows["train"][r])
        batch["label"] = torch.from_numpy(arrays.collision[rows["train"][r]])
        return batch

    def loss_of(batch: dict) -> dict:
        out = model(batch["rgbd"], batch["placement"], batch["target"])
        return {"loss": model.loss(out, batch["label"])}

    def validate() -> dict:
        return cam_metrics(model, arrays, rows["val"], options.batch_size)

    fit(model, run, options, len(rows["train"]), make_batch, loss_of, validate, progress)
    load_best(model, run)
    model.eval()
    with torch.no_grad():
        metrics = cam_metrics(model, arrays, rows["test"], options.batch_size)
    (run / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n", encoding="utf-8")
    return metrics


# ---- captioner -------------------------------------------------------------------------
def train_captioner(data_dir: str | Path, cam_run: str | Path, run: str | Path, options: TrainOptions,
                    method: str = "nnfcm", lang: str = "en", limit: int | None = None,
                    progress: bool = True) -> dict:
    """Train a captioner on the ``caption`` split with the frozen CAM; build its datastore."""
    check_method(method)  # before any work
    run = Path(run)
    cam, cam_config = load_cam(cam_run)
    splits = DatasetDir(data_dir).splits()["caption"]
    parts = {p: limit_indices(splits[p], limit) for p in ("train", "val", "test")}
    arrays = load_arrays(data_dir, sorted(set().union(*parts.values())), progress=progress)
    train_refs = [tokenize(t, lang) for k in parts["train"] for t in arrays.captions[k][lang]]
    vocab = Vocabulary.build(train_refs)
    model = build_captioner(method, CaptionerConfig(vocab_size=len(vocab)))
    model_config = model.config
    config = {"kind": "captioner", "method": method, "lang": lang, "data": str(Path(data_dir).resolve()),
              "cam_run": str(Path(cam_run).resolve()), "model": model_config.to_dict(), "train": asdict(options),
              "limit": limit, "decode": asdict(DecodeOptions() if method in KNN_METHODS else DecodeOptions(lam=0.0))}
    write_config(run, config)
    finished = finished_run(run, method)
    if finished is not None:
        return finished
    (run / "vocab.json").write_text(vocab.to_json() + "\n", encoding="utf-8")
    data = {p: caption_data(arrays, cam, parts[p], vocab, lang) for p in ("train", "val")}

    def make_batch(r: np.ndarray, rng: np.random.Generator) -> dict:
        choice = [int(rng.integers(len(data["train"].tokens[i]))) for i in r]
        return captioner_batch(data["train"], r, choice)

    def validate() -> dict:
        total: dict[str, float] = {}
        for r in batches(len(data["val"].index), options.batch_size, None):
            for key, value in model(captioner_batch(data["val"], r)).items():
                total[key] = total.get(key, 0.0) + float(value) * len(r)
        return {k: v / len(data["val"].index) for k, v in total.items()}

    fit(model, run, options, len(data["train"].index), make_batch, model, validate, progress)
    load_best(model, run)
    model.eval()
    if method in KNN_METHODS:
        build_datastore(model, data["train"]).save(run / "datastore.pt")
    return finished_run(run, method)


@torch.no_grad()
def build_datastore(model: CaptionModel, data: CaptionData, batch_size: int = 32) -> Datastore:
    """Keys: z_t of every gold prefix of every training reference (teacher-forced, eval mode);
    values: the gold next token. Built once per run, saved with it."""
    builder = DatastoreBuilder(model.config.vocab_size, model.config.d_model)
    for r in batches(len(data.index), batch_size, None):
        for ref in range(max(len(data.tokens[i]) for i in r)):
            rows = np.array([i for i in r if ref < len(data.tokens[i])])
            batch = captioner_batch(data, rows, [ref] * len(rows))
            enc = encode_batch(model, batch)
            _, z = model.decode(enc, batch["tokens"][:, :-1])
            gold = batch["tokens"][:, 1:]
            keep = gold != PAD
            builder.add(z[keep], gold[keep])
    return builder.build()
