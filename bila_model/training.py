"""The training loop shared by every model: epochs, validation, early stopping, checkpoints, resume.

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
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

Batch = dict[str, torch.Tensor]


@dataclass(frozen=True)
class TrainOptions:
    epochs: int = 30
    batch_size: int = 16
    lr: float = 1e-4
    gl_alpha: float = 5.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0 or self.gl_alpha <= 0:
            raise ValueError(f"bad training options {self}: epochs, batch size, lr and alpha must be positive")


@dataclass
class History:
    epochs: list[dict] = field(default_factory=list)
    best_epoch: int = -1
    best_val: float = math.inf
    stopped: str = ""


def generalization_loss(val: float, best: float) -> float:
    """Prechelt's GL in percent: how much worse than the best so far this validation loss is."""
    return 100.0 * (val / best - 1.0) if best > 0 and math.isfinite(best) else 0.0


def batches(n: int, batch_size: int, rng: np.random.Generator | None) -> Iterator[np.ndarray]:
    """Row indices of each batch: shuffled by ``rng`` (training) or in order (evaluation)."""
    order = rng.permutation(n) if rng is not None else np.arange(n)
    for start in range(0, n, batch_size):
        yield order[start:start + batch_size]


def load_weights(model: torch.nn.Module, state: dict, source: Path) -> None:
    """``model.load_state_dict(state)``, failing in one actionable line when ``source`` holds the
    weights of another version of the model (a run trained before its architecture changed)."""
    try:
        model.load_state_dict(state)
    except RuntimeError as error:
        reason = str(error).splitlines()[0].rstrip(":. ")
        raise ValueError(f"{source} holds {type(model).__name__} weights of another code version ({reason}); "
                         f"move {source.parent} away and train it again") from None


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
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
    plt.close(fig)
