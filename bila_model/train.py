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
  the lowest validation loss (model selection on validation only, never test). Which
  validation quantity E is, is ``stop_on`` (`STOP_ON`).
* Every epoch writes ``last.pt`` (model, optimizer, epoch, history and the batch
  generator's state: an interrupted run resumes exactly there), ``best.pt`` (state
  dict of the best epoch), ``log.csv`` and ``curves.png``. Checkpoints are plain state
  dicts and CPU tensors, loaded with ``torch.load(weights_only=True)``, and written
  through a temporary file (a run killed while writing keeps the previous one).

Reproducibility: torch's generator is seeded before the model is built (it used to
be seeded only once training started, so initialisation was not reproducible), and
again at the start of every epoch from (seed, epoch, rank), so a resumed run draws
the dropout masks an uninterrupted one draws without storing torch's generator;
numpy's generator (the batch order, which reference caption) is stored in
``last.pt``. The same command and seed give bit-identical weights on the CPU.

Devices and processes (`bila_model.devices`, `bila_model.distributed`): the model
trains on ``device`` (bf16 autocast on CUDA); under torchrun every process builds the
same global batch, trains on its rows with DistributedDataParallel and loss terms
scaled so that the step equals one process's on the whole batch; validation is
spread over the processes by whole batches and gathered, so every rank gets the same
numbers; rank 0 alone writes the run folder. Each training session appends its
device, precision, world size, backend and library versions to ``config.json``'s
``"runtime"`` list (`bila_model.runs`), which resuming elsewhere may extend.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from bila_model.devices import autocast, describe, module_device, precision, to_device, versions
from bila_model.distributed import (
    Context,
    Shard,
    data_parallel,
    global_batchnorm,
    main_first,
    map_batches,
    mean_over_ranks,
    on_main,
    session,
)
from bila_model.evaluate import cam_metrics
from bila_model.features import caption_data
from bila_model.inputs import (
    IMAGE_SIZE,
    CaptionData,
    batches,
    cam_targets,
    captioner_batch,
    image_batch,
    limit_indices,
    load_arrays,
    scale_images,
)
from bila_model.models import (
    CAMLESS_METHODS,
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
)
from bila_model.models.captioner import Encoded
from bila_model.runs import (
    cpu_state,
    finished_run,
    load_best,
    load_cam,
    load_weights,
    record_session,
    save_atomic,
    write_config,
)
from bila_model.vocab import PAD, Vocabulary
from bila_sim import ConfigError, DatasetDir
from bila_sim.data import PIPELINES
from bila_sim.files import write_text
from bila_sim.language import tokenize

Batch = dict[str, torch.Tensor]


@dataclass(frozen=True)
class TrainOptions:
    """How any model is trained (the paper's settings; stored in every run's config)."""

    epochs: int = 30  # most epochs; early stopping may end training sooner
    batch_size: int = 16  # the global batch, whatever the number of processes
    lr: float = 1e-4  # Adam's learning rate (betas 0.9, 0.999)
    gl_alpha: float = 5.0  # stop once Prechelt's generalization loss exceeds this (percent)
    seed: int = 0  # seeds the initialisation, torch's generator and the batch order
    stop_on: str = "loss"  # the validation quantity of early stopping and model selection (see STOP_ON)

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0 or self.gl_alpha <= 0:
            raise ConfigError(f"bad training options {self}: epochs, batch size, lr and alpha must be positive")
        if self.seed < 0:
            raise ConfigError(f"bad training options {self}: the seed must not be negative")
        if self.stop_on not in STOP_ON:
            raise ConfigError(f"unknown --stop-on {self.stop_on!r}; valid ones are: {', '.join(STOP_ON)}")


STOP_ON = ("loss", "ce")
"""What early stopping watches on validation: ``loss``, the training objective (for a captioner the
paper's 0.9 CE + 5 InfoNCE), or ``ce``, a captioner's cross-entropy alone (the InfoNCE can rise while the
CE, what decoding reads, still falls: results/early-stopping.md compares the two)."""


@dataclass
class History:
    epochs: list[dict] = field(default_factory=list)
    best_epoch: int = -1
    best_val: float = math.inf
    stopped: str = ""


def generalization_loss(val: float, best: float) -> float:
    """Prechelt's GL in percent: how much worse than the best so far this validation loss is."""
    return 100.0 * (val / best - 1.0) if best > 0 and math.isfinite(best) else 0.0


def seed_everything(seed: int) -> None:
    """Seed torch's generators (CPU and CUDA) before a model is built: its initialisation then
    depends on the seed only (and under torchrun every rank builds the same model)."""
    torch.manual_seed(seed)


def epoch_seed(seed: int, epoch: int, rank: int) -> int:
    """The seed of torch's generator (dropout) for ``epoch`` (0-based) on ``rank``."""
    return int(np.random.SeedSequence([seed, epoch, rank]).generate_state(1, np.uint64)[0])


def runtime_facts(context: Context) -> dict:
    """How this session trains: device, precision, world size, backend, threads and library versions."""
    return {"device": describe(context.device), "precision": precision(context.device),
            "world_size": context.world, "backend": context.backend, "threads": torch.get_num_threads(),
            **versions()}


class _Step(nn.Module):
    """What DDP wraps: the model (its parameters) and the loss of a batch, so that DDP's forward,
    which prepares the gradient averaging, runs the loss, whatever ``loss_of`` calls inside."""

    def __init__(self, model: nn.Module, loss_of: Callable[..., dict[str, torch.Tensor]]) -> None:
        super().__init__()
        self.model = model
        self._loss_of = (loss_of,)  # a tuple: ``loss_of`` may be the model itself, not a second submodule

    def forward(self, batch: Batch, shard: Shard) -> dict[str, torch.Tensor]:
        return self._loss_of[0](batch, shard=shard)


def _read_last(path: Path) -> dict | None:
    return torch.load(path, map_location="cpu", weights_only=True) if path.exists() else None


def _cpu(value):
    """A (nested) optimizer state with CPU tensors."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, dict):
        return {k: _cpu(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_cpu(v) for v in value)
    return value


def fit(model: torch.nn.Module, run: Path, options: TrainOptions, n_train: int,
        make_batch: Callable[[np.ndarray, np.random.Generator], Batch],
        loss_of: Callable[..., dict[str, torch.Tensor]], validate: Callable[[], dict[str, float]],
        progress: bool = True, *, context: Context | None = None, stop_after: int | None = None) -> History:
    """Train ``model``, resuming from ``run/last.pt`` when it exists.

    ``make_batch(rows, rng)`` builds the (global) batch of training rows ``rows`` on the
    CPU, drawing any randomness (which reference caption) from ``rng``, whose state the
    checkpoint keeps; every process builds the same one. ``loss_of(batch)`` returns a dict
    with "loss" (and any terms to log) for a batch on the model's device; under several
    processes it is called as ``loss_of(batch, shard=shard)`` with this rank's rows and
    returns this rank's shares of the terms (`bila_model.distributed.Shard`).
    ``validate()`` returns validation metrics with ``options.stop_on`` (the early-stopping quantity),
    the same on every rank. ``context`` is this process's place in a torchrun world
    (default: alone, on the model's device). ``stop_after`` ends this call once that many
    epochs are done in all, the run left resumable (no ``history.json``): for jobs with a
    time limit, and for tests of resuming.
    """
    context = context or Context(device=module_device(model))
    device, main = context.device, context.is_main
    if main:
        run.mkdir(parents=True, exist_ok=True)
    optimizer = torch.optim.Adam(model.parameters(), lr=options.lr, betas=(0.9, 0.999), fused=True)
    rng = np.random.default_rng(options.seed)
    history = _resume(run / "last.pt", model, optimizer, rng, context)

    def more() -> bool:
        done = len(history.epochs)
        return done < options.epochs and not history.stopped and (stop_after is None or done < stop_after)

    if main and more():
        record_session(run, {**runtime_facts(context), "first_epoch": len(history.epochs) + 1})
    with global_batchnorm(model, context):
        unused = getattr(model, "ddp_find_unused_parameters", False)  # a model that never uses some parameters
        net = data_parallel(_Step(model, loss_of), unused) if context.world > 1 else None
        while more():
            epoch = len(history.epochs)
            start = time.perf_counter()
            means = _train_epoch(model, net, loss_of, make_batch, optimizer, rng, options, n_train, epoch, context,
                                 progress)
            train_seconds = time.perf_counter() - start
            model.eval()
            with torch.no_grad(), autocast(device):
                val = validate()
            row = {"epoch": epoch + 1, **{f"train_{k}": v for k, v in means.items()},
                   **{f"val_{k}": v for k, v in val.items()}, "seconds": time.perf_counter() - start,
                   "train_seconds": train_seconds}
            if options.stop_on not in val:
                raise ConfigError(f"--stop-on {options.stop_on} is not a validation quantity of this model "
                                  f"(it has {', '.join(val)})")
            _end_epoch(run, model, optimizer, rng, options, history, row, val[options.stop_on], main, progress)
    if not history.stopped and len(history.epochs) >= options.epochs:
        history.stopped = f"reached {options.epochs} epochs"
    if main and history.stopped:
        write_text(run / "history.json", json.dumps(asdict(history), indent=1) + "\n")
    return history


def _resume(last: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, rng: np.random.Generator,
            context: Context) -> History:
    """The history of the epochs done, with ``model``, ``optimizer`` and ``rng`` where ``last`` left them
    (rank 0 reads it; every rank resumes from it); a new history when there is none."""
    state = on_main(context, _read_last, last)
    if state is None:
        return History()
    load_weights(model, state["model"], last)
    optimizer.load_state_dict(state["optimizer"])
    rng.bit_generator.state = state["rng"]
    return History(**state["history"])


def _train_epoch(model: torch.nn.Module, net: nn.Module | None, loss_of: Callable[..., dict[str, torch.Tensor]],
                 make_batch: Callable[[np.ndarray, np.random.Generator], Batch], optimizer: torch.optim.Optimizer,
                 rng: np.random.Generator, options: TrainOptions, n_train: int, epoch: int, context: Context,
                 progress: bool) -> dict[str, float]:
    """One pass over the training rows in ``rng``'s order (``net``: the DDP wrapper under several processes);
    the means of the loss terms over the epoch's rows, the same on every rank."""
    device = context.device
    torch.manual_seed(epoch_seed(options.seed, epoch, context.rank))
    model.train()
    count = 0
    keys: list[str] = []
    sums: torch.Tensor | None = None
    bar = tqdm(list(batches(n_train, options.batch_size, rng)), desc=f"epoch {epoch + 1}/{options.epochs}",
               unit="batch", disable=not (progress and context.is_main), leave=False)
    for step, rows in enumerate(bar):
        batch = make_batch(rows, rng)
        with autocast(device):
            if net is None:
                terms = loss_of(to_device(batch, device))
            else:
                shard = Shard.of(context, len(rows))
                terms = net(to_device(shard.rows(batch), device), shard=shard)
        optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        optimizer.step()
        keys = list(terms)
        values = mean_over_ranks(context, torch.stack([v.detach().float() for v in terms.values()]))
        weighted = values.double() * len(rows)  # summed on the device: no wait for it at every step
        sums = weighted if sums is None else sums + weighted
        count += len(rows)
        if not bar.disable and step % 10 == 0:
            bar.set_postfix(loss=f"{float(sums[keys.index('loss')]) / count:.3f}", refresh=False)
    means = dict(zip(keys, (sums / count).tolist(), strict=True)) if sums is not None else {}
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return means


def _end_epoch(run: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, rng: np.random.Generator,
               options: TrainOptions, history: History, row: dict, watched: float, main: bool, progress: bool
               ) -> None:
    """Add an epoch's ``row`` to ``history``: whether ``watched`` (its `TrainOptions.stop_on`) is the best
    so far, its generalization loss and whether training stops; rank 0 writes ``best.pt`` (a new best),
    ``last.pt`` (to resume from) and the log."""
    epoch = row["epoch"]
    if watched < history.best_val:
        history.best_val, history.best_epoch = watched, epoch
        if main:
            save_atomic(cpu_state(model), run / "best.pt")
    row["gl"] = generalization_loss(watched, history.best_val)
    history.epochs.append(row)
    if row["gl"] > options.gl_alpha:
        history.stopped = f"generalization loss {row['gl']:.1f} > {options.gl_alpha} after epoch {epoch}"
    if main:
        save_atomic({"model": cpu_state(model), "optimizer": _cpu(optimizer.state_dict()),
                     "history": asdict(history), "rng": rng.bit_generator.state}, run / "last.pt")
        write_log(run, history)
        if progress:
            tqdm.write(f"epoch {epoch}: " + ", ".join(f"{k} {v:.4f}" for k, v in row.items() if k not in ("epoch",)))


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


def _fit_to_best(model: torch.nn.Module, run: Path, options: TrainOptions, n_train: int, make_batch, loss_of,
                 validate, progress: bool, context, stop_after: int | None) -> dict | None:
    """`fit`, then the best epoch loaded into ``model`` (eval mode) on the main rank. Returns what
    the caller returns instead of going on, or None to go on: the summary of a run paused by
    ``stop_after``, or ``{}`` on the other ranks (rank 0 alone finishes a run)."""
    history = fit(model, run, options, n_train, make_batch, loss_of, validate, progress,
                  context=context, stop_after=stop_after)
    if not history.stopped:
        return {"paused_after_epoch": len(history.epochs)}
    if not context.is_main:
        return {}
    load_best(model, run)
    model.eval()
    return None


# ---- CAM ---------------------------------------------------------------------------------
def train_cam(data_dir: str | Path, run: str | Path, options: TrainOptions, limit: int | None = None,
              progress: bool = True, *, device: str | torch.device | None = "auto",
              cam_config: CamConfig | None = None, split: str = "cam", stop_after: int | None = None) -> dict:
    """Train the CAM on ``split`` (default ``cam``: every episode; ``cam_unseen_room`` and
    ``cam_unseen_objects`` feed the generalisation pipelines); returns its test metrics.

    ``device``: ``auto`` (CUDA when available), ``cpu``, ``cuda`` or ``cuda:N``. Under
    torchrun the processes share each batch and rank 0 writes the run and returns the
    metrics (the other ranks return ``{}``). ``cam_config``: the model's size and mode (default
    `CamConfig()`, supervised). ``stop_after``: see `fit`; the result is then ``{"paused_after_epoch": E}``.
    """
    run = Path(run)
    with session(device) as context:
        splits = _split(data_dir, split, CAM_SPLITS)
        parts = {p: limit_indices(splits[p], limit) for p in ("train", "val", "test")}
        config = {"kind": "cam", "data": str(Path(data_dir).resolve()), "split": split,
                  "cam": (cam_config or CamConfig()).to_dict(), "train": asdict(options), "limit": limit,
                  "image_size": IMAGE_SIZE}
        on_main(context, write_config, run, config)
        with main_first(context):  # rank 0 decodes and caches the arrays, the others read the cache
            arrays = load_arrays(data_dir, sorted(set().union(*parts.values())), progress=progress and context.is_main)
        seed_everything(options.seed)
        model = CollisionAttentionModel(CamConfig(**config["cam"])).to(context.device)
        rows = {p: arrays.rows(v) for p, v in parts.items()}

        def make_batch(r: np.ndarray, rng: np.random.Generator) -> dict:
            picked = rows["train"][r]  # uint8 images: scaled after the move to the device
            return {**image_batch(arrays, picked), **{f"truth_{k}": v for k, v in cam_targets(arrays, picked).items()}}

        def loss_of(batch: dict, shard: Shard | None = None) -> dict:
            batch = scale_images(batch)
            targets = {k.removeprefix("truth_"): v for k, v in batch.items() if k.startswith("truth_")}
            return model.loss(model(batch), targets, shard)

        def validate() -> dict:
            return cam_metrics(model, arrays, rows["val"], options.batch_size, context)

        early = _fit_to_best(model, run, options, len(rows["train"]), make_batch, loss_of, validate, progress,
                             context, stop_after)
        if early is not None:
            return early
        with torch.no_grad():
            metrics = cam_metrics(model, arrays, rows["test"], options.batch_size)
        write_text(run / "metrics.json", json.dumps(metrics, indent=1) + "\n")
        return metrics


CAM_SPLITS = ("cam", "cam_unseen_room", "cam_unseen_objects")
"""The splits a CAM trains on."""


def _split(data_dir: str | Path, name: str, valid: tuple[str, ...]) -> dict[str, list[int]]:
    if name not in valid:
        raise ConfigError(f"unknown split {name!r}; valid ones are: {', '.join(valid)}")
    return DatasetDir(data_dir).splits()[name]


# ---- captioner -------------------------------------------------------------------------
def _captioner_config(vocab_size: int, overrides: dict | None) -> CaptionerConfig:
    names = {f.name for f in fields(CaptionerConfig)} - {"vocab_size"}
    unknown = sorted(set(overrides or {}) - names)
    if unknown:
        raise ConfigError(f"unknown captioner setting(s) {', '.join(unknown)}; "
                          f"valid ones are: {', '.join(sorted(names))}")
    return CaptionerConfig(vocab_size=vocab_size, **(overrides or {}))


def train_captioner(data_dir: str | Path, cam_run: str | Path | None, run: str | Path, options: TrainOptions,
                    method: str = "nnfcm", lang: str = "en", limit: int | None = None,
                    progress: bool = True, *, device: str | torch.device | None = "auto",
                    captioner_config: dict | None = None, pipeline: str = "caption",
                    stop_after: int | None = None) -> dict:
    """Train a captioner on ``pipeline``'s captioning split with the frozen CAM; build its datastore.

    ``pipeline``: ``caption`` (the paper's), ``caption_mixed`` (safe episodes too: the captioner learns
    to say that nothing will be hit), ``unseen_room`` or ``unseen_objects``; the CAM run must
    have been trained on the CAM split that feeds it (``bila_sim.data.PIPELINES``), so that no
    evaluation image was a CAM training image. ``cam_run`` is not read by ``nnfcm-no-cam``, which has
    no CAM (None is then allowed). ``device`` and torchrun as in `train_cam` (rank 0 builds the
    datastore and returns the summary; the other ranks return ``{}``). ``captioner_config``:
    `CaptionerConfig` fields to change (e.g. ``{"dropout": 0.0}``; the vocabulary size comes from the
    data). ``stop_after``: see `fit`.
    """
    check_method(method)  # before any work
    run = Path(run)
    if pipeline not in PIPELINES:
        raise ConfigError(f"unknown captioning pipeline {pipeline!r}; valid ones are: {', '.join(PIPELINES)}")
    with session(device) as context:
        device = context.device
        cam = None
        if method not in CAMLESS_METHODS:
            if cam_run is None:
                raise ConfigError(f"{method} reads a trained CAM: give its run folder (--cam)")
            cam, cam_config = load_cam(cam_run, device)
            if cam_config.get("split", "cam") != PIPELINES[pipeline]:
                raise ConfigError(f"the CAM run {cam_run} was trained on {cam_config.get('split', 'cam')!r}, but the "
                                  f"{pipeline} pipeline needs one trained on {PIPELINES[pipeline]!r} (its test "
                                  "episodes would be CAM training images): train one with --split "
                                  f"{PIPELINES[pipeline]}")
        splits = DatasetDir(data_dir).splits()[pipeline]
        parts = {p: limit_indices(splits[p], limit) for p in ("train", "val", "test")}
        with main_first(context):
            arrays = load_arrays(data_dir, sorted(set().union(*parts.values())), progress=progress and context.is_main)
        train_refs = [tokenize(t, lang) for k in parts["train"] for t in arrays.captions[k][lang]]
        vocab = Vocabulary.build(train_refs)
        model_config = _captioner_config(len(vocab), captioner_config)
        seed_everything(options.seed)
        model = build_captioner(method, model_config).to(device)
        config = {"kind": "captioner", "method": method, "lang": lang, "data": str(Path(data_dir).resolve()),
                  "pipeline": pipeline, "cam_run": str(Path(cam_run).resolve()) if cam is not None else None,
                  "model": model.config.to_dict(), "train": asdict(options), "limit": limit,
                  "decode": asdict(DecodeOptions() if method in KNN_METHODS else DecodeOptions(lam=0.0))}
        on_main(context, write_config, run, config)
        finished = on_main(context, finished_run, run, method)
        if finished is not None:
            return finished
        on_main(context, write_text, run / "vocab.json", vocab.to_json() + "\n")
        data = {p: caption_data(arrays, cam, parts[p], vocab, lang) for p in ("train", "val")}
        val_batches = list(batches(len(data["val"].index), options.batch_size, None))

        def make_batch(r: np.ndarray, rng: np.random.Generator) -> dict:
            choice = [int(rng.integers(len(data["train"].tokens[i]))) for i in r]
            return captioner_batch(data["train"], r, choice)

        def validate_batch(i: int) -> dict[str, float]:
            r = val_batches[i]
            return {k: float(v) * len(r) for k, v in model(to_device(captioner_batch(data["val"], r), device)).items()}

        def validate() -> dict:
            total: dict[str, float] = {}
            for part in map_batches(context, validate_batch, len(val_batches)):
                for key, value in part.items():
                    total[key] = total.get(key, 0.0) + value
            return {k: v / len(data["val"].index) for k, v in total.items()}

        early = _fit_to_best(model, run, options, len(data["train"].index), make_batch, model, validate, progress,
                             context, stop_after)
        if early is not None:
            return early
        if method in KNN_METHODS:
            build_datastore(model, data["train"]).save(run / "datastore.pt")
        return finished_run(run, method)


@torch.no_grad()
def build_datastore(model: CaptionModel, data: CaptionData, batch_size: int = 32) -> Datastore:
    """Keys: z_t of every gold prefix of every training reference (teacher-forced, eval mode);
    values: the gold next token. Built once per run, saved with it.

    The episodes of a batch are encoded once for all their references (again only where a
    reference's rows are fewer, when episodes have fewer references): the encoder does not
    read the caption, so this is the same computation on the same rows, the same bits."""
    builder = DatastoreBuilder(model.config.vocab_size, model.config.d_model)
    device = module_device(model)  # in fp32 on the model's device, like decoding
    for r in batches(len(data.index), batch_size, None):
        encoded: tuple[np.ndarray, Encoded] | None = None
        for ref in range(max(len(data.tokens[i]) for i in r)):
            rows = np.array([i for i in r if ref < len(data.tokens[i])])
            batch = to_device(captioner_batch(data, rows, [ref] * len(rows)), device)
            if encoded is None or not np.array_equal(encoded[0], rows):
                encoded = rows, model.encode(batch)
            _, z = model.decode(encoded[1], batch["tokens"][:, :-1])
            gold = batch["tokens"][:, 1:]
            keep = gold != PAD
            builder.add(z[keep], gold[keep])
    return builder.build()
