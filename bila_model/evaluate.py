"""Evaluation: the CAM's collision metrics, and decoding and scoring a captioner on a split.

Everything runs on the device of the model it is given (`evaluate` takes ``device``), in
fp32 (see `bila_model.devices`); the CAM's metrics during training are spread over the
processes of a torchrun world by whole batches and gathered back in order.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import roc_auc_score

from bila_model.data import (
    CaptionData,
    EpisodeArrays,
    Vocabulary,
    batches,
    caption_data,
    captioner_batch,
    image_tensors,
    limit_indices,
    load_arrays,
)
from bila_model.devices import module_device, resolve, to_device
from bila_model.distributed import Context, map_batches
from bila_model.metrics import CaptionScorer, GroundTruth, grounded_scores
from bila_model.models import CaptionModel, CollisionAttentionModel, Datastore, DecodeOptions, encode_batch, generate
from bila_model.runs import load_cam, load_captioner
from bila_sim import DatasetDir, touched_obstacles


def collided_mask(arrays: EpisodeArrays, row: int, size: int) -> np.ndarray:
    """Pixels (at ``size``) of the obstacles the episode's outcomes say were touched."""
    touched = touched_obstacles(arrays.outcomes[int(arrays.index[row])])
    seg = arrays.segmentation[row]
    mask = np.isin(seg, list(touched)).astype(np.float32)
    n = seg.shape[0] // size
    return mask.reshape(size, n, size, n).mean(axis=(1, 3))


def cam_metrics(model: CollisionAttentionModel, arrays: EpisodeArrays, rows: np.ndarray,
                batch_size: int, context: Context | None = None) -> dict[str, float]:
    """Loss, accuracy, F1, AUROC, and the attention mass on the truly collided objects.

    With a ``context`` of several processes, its ranks share the batches and all get the
    numbers of one process.
    """
    device = module_device(model)
    chunks = list(batches(len(rows), batch_size, None))

    def one(i: int) -> tuple[float, np.ndarray, list[float]]:
        r = chunks[i]
        batch = image_tensors(arrays, rows[r], device)
        out = model(batch["rgbd"], batch["placement"], batch["target"])
        label = torch.from_numpy(arrays.collision[rows[r]]).to(device)
        loss = float(model.loss(out, label)) * len(r)
        attention = out.attention.float().cpu().numpy()
        masses = []
        for a, row in zip(attention, rows[r], strict=True):
            if arrays.collision[row]:
                m = collided_mask(arrays, row, a.shape[0])
                if m.sum() > 0:
                    masses.append(float((a * m).sum() / max(a.sum(), 1e-9)))
        return loss, torch.sigmoid(out.logit.float()).cpu().numpy(), masses

    results = map_batches(context, one, len(chunks))
    losses = [loss for loss, _, _ in results]
    probs = [p for _, p, _ in results]
    masses = [m for _, _, batch_masses in results for m in batch_masses]
    p = np.concatenate(probs)
    y = arrays.collision[rows].astype(bool)
    pred = p >= 0.5
    tp, fp, fn = (pred & y).sum(), (pred & ~y).sum(), (~pred & y).sum()
    return {"loss": float(sum(losses) / len(rows)), "accuracy": float((pred == y).mean()),
            "f1": float(2 * tp / max(2 * tp + fp + fn, 1)), "auroc": _auroc(p, y),
            "attention_on_collided": float(np.mean(masses)) if masses else float("nan")}


def predict(model: CaptionModel, vocab: Vocabulary, data: CaptionData, options: DecodeOptions,
            store: Datastore | None, lang: str, batch_size: int = 128) -> list[str]:
    """Decoded sentences for every episode of ``data`` (on the model's device). Batches are large
    because exact search reads every key once per step whatever the batch's size."""
    device = module_device(model)
    out = []
    for r in batches(len(data.index), batch_size, None):
        enc = encode_batch(model, to_device(captioner_batch(data, r), device))
        out += [vocab.decode(ids, lang) for ids in generate(model, enc, options, store)]
    return out


@dataclass
class EvalSplit:
    """A split loaded once for scoring: the captioner inputs and each episode's ground truth."""

    name: str
    data: CaptionData
    truth: dict  # episode id (str) -> bila_model.metrics.GroundTruth

    @property
    def keys(self) -> list[str]:
        return [str(k) for k in self.data.index]


def load_split(config: dict, vocab: Vocabulary, split: str, data_dir: str | Path | None = None,
               limit: int | None = None, progress: bool = True, device: torch.device | str | None = None
               ) -> EvalSplit:
    """``split`` of the run's caption split (or of ``data_dir``), through the run's frozen CAM (run on
    ``device``, default the CPU)."""
    data_dir = data_dir or config["data"]
    cam, _ = load_cam(config["cam_run"], device)
    limit = limit if limit is not None else config["limit"]
    indices = limit_indices(DatasetDir(data_dir).splits()["caption"][split], limit)
    arrays = load_arrays(data_dir, indices, progress=progress)
    truth = {}
    for k in indices:
        truth[str(k)] = GroundTruth(arrays.outcomes[k], arrays.names[k], bool(arrays.collision[arrays.rows([k])[0]]))
    return EvalSplit(split, caption_data(arrays, cam, indices, vocab, config["lang"]), truth)


def score_split(model: CaptionModel, vocab: Vocabulary, store: Datastore | None, split: EvalSplit,
                options: DecodeOptions, lang: str, scorer: CaptionScorer) -> tuple[dict, dict, dict[str, str]]:
    """Decode ``split`` and score it: corpus metrics, per-episode scores and the predictions.

    The n-gram metrics come from pycocoevalcap over the whole split in one call
    (``scorer``); the grounded accuracies
    from the episodes' outcome records.
    """
    start = time.perf_counter()
    sentences = predict(model, vocab, split.data, options, store, lang)
    seconds = time.perf_counter() - start
    predictions = {k: s or "." for k, s in zip(split.keys, sentences, strict=True)}
    references = dict(zip(split.keys, split.data.references, strict=True))
    ngram = scorer.score(predictions, references, lang)
    grounded = grounded_scores(predictions, split.truth, lang)
    metrics = {"split": split.name, "episodes": len(split.keys), **asdict(options),
               "knn": store is not None and options.lam > 0, **ngram.corpus,
               **{f"grounded_{k}": v for k, v in grounded.corpus.items()}, "decode_seconds": seconds}
    per_item = {**ngram.per_item, **{f"grounded_{k}": v for k, v in grounded.per_item.items()}}
    return metrics, per_item, predictions


def evaluate(run: str | Path, split: str = "test", beam: int = 1, data_dir: str | Path | None = None,
             limit: int | None = None, progress: bool = True, decode: dict | None = None,
             tag: str | None = None, *, device: str | torch.device | None = "auto") -> dict:
    """Decode ``split`` with a captioner run and score it; writes predictions and metrics JSON.

    Decoding uses the run's options with ``beam`` and any of ``decode``'s
    (``lam``, ``temperature``, ``k``) instead; the files are named
    ``{predictions,metrics}-{split}-{tag or beam<N>}.json``. The CAM, the captioner and the
    datastore's search run on ``device`` (``auto``: CUDA when available).
    """
    run = Path(run)
    device = resolve(device)
    model, vocab, config, store = load_captioner(run, device)
    options = DecodeOptions(**{**config["decode"], "beam": beam, **(decode or {})})
    loaded = load_split(config, vocab, split, data_dir, limit, progress, device)
    with CaptionScorer() as scorer:
        metrics, per_item, predictions = score_split(model, vocab, store, loaded, options, config["lang"], scorer)
    name = f"{split}-{tag or f'beam{beam}'}"
    (run / f"predictions-{name}.json").write_text(json.dumps(
        [{"episode": int(k), "prediction": predictions[k], "references": refs}
         for k, refs in zip(loaded.keys, loaded.data.references, strict=True)],
        ensure_ascii=False, indent=1) + "\n", encoding="utf-8")
    (run / f"metrics-{name}.json").write_text(json.dumps({**metrics, "per_item": per_item}, indent=1) + "\n",
                                              encoding="utf-8")
    return metrics


def _auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (scikit-learn's, ties averaged); NaN when one class is absent."""
    if labels.all() or not labels.any():
        return float("nan")
    return float(roc_auc_score(labels, scores))
