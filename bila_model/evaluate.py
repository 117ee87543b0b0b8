"""Evaluation: the CAM's collision metrics, and decoding and scoring a captioner on a split.

Everything runs on the device of the model it is given (`evaluate` takes ``device``), in
fp32 (see `bila_model.devices`); the CAM's metrics during training are spread over the
processes of a torchrun world by whole batches and gathered back in order.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import roc_auc_score

from bila_model.devices import module_device, resolve, to_device
from bila_model.distributed import Context, map_batches
from bila_model.features import caption_data
from bila_model.inputs import (
    CaptionData,
    EpisodeArrays,
    batches,
    cam_targets,
    captioner_batch,
    image_tensors,
    limit_indices,
    load_arrays,
)
from bila_model.metrics import CaptionScorer, GroundTruth, grounded_scores
from bila_model.models import CaptionModel, CollisionAttentionModel, Datastore, DecodeOptions, generate
from bila_model.runs import load_cam, load_captioner
from bila_model.vocab import Vocabulary
from bila_sim import ConfigError, DatasetDir
from bila_sim.data import PIPELINES, Prediction, write_metrics, write_predictions


def map_density(attention: np.ndarray, mask: np.ndarray) -> float:
    """How much a map points at a region: its mean on ``mask`` (weights in [0, 1], e.g. the touched
    obstacles' cover of each cell) over its mean on the whole image (1.0: no preference; NaN: an
    empty mask or an all-zero map)."""
    if mask.sum() <= 0 or attention.mean() <= 0:
        return float("nan")
    return float((attention * mask).sum() / mask.sum() / attention.mean())


def f1_score(pred: np.ndarray, truth: np.ndarray) -> float:
    """F1 of boolean predictions ``pred`` against ``truth`` (1.0 when both are empty)."""
    tp, fp, fn = (pred & truth).sum(), (pred & ~truth).sum(), (~pred & truth).sum()
    return float(2 * tp / (2 * tp + fp + fn)) if tp + fp + fn else 1.0


def cam_metrics(model: CollisionAttentionModel, arrays: EpisodeArrays, rows: np.ndarray,
                batch_size: int, context: Context | None = None) -> dict[str, float]:
    """The CAM's loss terms (``loss`` is what early stopping reads), its collision accuracy, F1 and
    AUROC, and how well it localises the collision:

    * ``density``: the map's mean on the touched obstacles' pixels over its image mean
      (`map_density`), averaged over the colliding episodes where a touched obstacle is visible;
      ``attention_on_collided``: the share of the map's mass on those pixels;
    * supervised mode: ``touch_f1`` over every visible obstacle (probability >= 0.5 against
      touched), ``touch_auroc``, ``type_accuracy`` (the catalogue type of every visible obstacle), and
      ``obstacle_accuracy`` / ``obstacle_auroc``: the collision predicted as "some visible obstacle
      will be touched" (the largest touch probability), beside the perception branch's.

    With a ``context`` of several processes, its ranks share the batches and all get the
    numbers of one process.
    """
    device = module_device(model)
    chunks = list(batches(len(rows), batch_size, None))

    def one(i: int) -> dict[str, np.ndarray | dict[str, float]]:
        r = rows[chunks[i]]
        targets = cam_targets(arrays, r)
        out = model(image_tensors(arrays, r, device))
        terms = {k: float(v) * len(r) for k, v in model.loss(out, to_device(targets, device)).items()}
        attention, masks = out.attention.float().cpu().numpy(), targets["mask"].numpy()
        colliding = [j for j in range(len(r)) if arrays.collision[r[j]] and masks[j].sum() > 0]
        visible = targets["type"].numpy() >= 0
        touch = torch.sigmoid(out.touch_logit.float()).cpu().numpy()
        return {"terms": terms, "p": torch.sigmoid(out.logit.float()).cpu().numpy(),
                "density": np.array([map_density(attention[j], masks[j]) for j in colliding]),
                "mass": np.array([(attention[j] * masks[j]).sum() / max(attention[j].sum(), 1e-9) for j in colliding]),
                "touch": touch[visible], "touched": targets["touched"].numpy()[visible] > 0.5,
                "type_right": (out.type_logit.argmax(-1).cpu().numpy() == targets["type"].numpy())[visible],
                "any_touch": np.where(visible, touch, 0.0).max(axis=1, initial=0.0)}

    results = map_batches(context, one, len(chunks))
    joined = {k: np.concatenate([res[k] for res in results]) for k in results[0] if k != "terms"}
    totals = {k: sum(res["terms"][k] for res in results) / len(rows) for k in results[0]["terms"]}
    y = arrays.collision[rows].astype(bool)
    pred = joined["p"] >= 0.5
    metrics = {**totals, "accuracy": float((pred == y).mean()), "f1": f1_score(pred, y),
               "auroc": auroc(joined["p"], y),
               "density": float(np.nanmean(joined["density"])) if len(joined["density"]) else float("nan"),
               "attention_on_collided": float(joined["mass"].mean()) if len(joined["mass"]) else float("nan")}
    if model.config.supervised:
        metrics.update(touch_f1=f1_score(joined["touch"] >= 0.5, joined["touched"]),
                       touch_auroc=auroc(joined["touch"], joined["touched"]),
                       type_accuracy=float(joined["type_right"].mean()) if len(joined["type_right"]) else float("nan"),
                       obstacle_accuracy=float(((joined["any_touch"] >= 0.5) == y).mean()),
                       obstacle_auroc=auroc(joined["any_touch"], y))
    return metrics


def predict(model: CaptionModel, vocab: Vocabulary, data: CaptionData, options: DecodeOptions,
            store: Datastore | None, lang: str, batch_size: int = 128) -> list[str]:
    """Decoded sentences for every episode of ``data`` (on the model's device). Batches are large
    because exact search reads every key once per step whatever the batch's size."""
    device = module_device(model)
    out = []
    for r in batches(len(data.index), batch_size, None):
        enc = model.encode(to_device(captioner_batch(data, r), device))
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
               limit: int | None = None, progress: bool = True, device: torch.device | str | None = None,
               pipeline: str | None = None) -> EvalSplit:
    """``split`` of the run's captioning split (or of ``pipeline``'s, one fed by the same CAM split:
    ``caption_mixed`` for a ``caption`` run), of the run's dataset (or of ``data_dir``), through the
    run's frozen CAM (run on ``device``, default the CPU) when it has one."""
    data_dir = data_dir or config["data"]
    own = config.get("pipeline", "caption")
    pipeline = pipeline or own
    if PIPELINES.get(pipeline) != PIPELINES[own]:
        feeds = [p for p, c in PIPELINES.items() if c == PIPELINES[own]]
        raise ConfigError(f"a run of the {own} pipeline is evaluated on {', '.join(feeds)} only (its CAM was "
                          f"trained on {PIPELINES[own]}), not on {pipeline!r}")
    cam = load_cam(config["cam_run"], device)[0] if config["cam_run"] is not None else None
    limit = limit if limit is not None else config["limit"]
    indices = limit_indices(DatasetDir(data_dir).splits()[pipeline][split], limit)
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
             tag: str | None = None, *, device: str | torch.device | None = "auto", pipeline: str | None = None
             ) -> dict:
    """Decode ``split`` with a captioner run and score it; writes predictions and metrics JSON.

    Decoding uses the run's options with ``beam`` and any of ``decode``'s
    (``lam``, ``temperature``, ``k``) instead; the files are named
    ``{predictions,metrics}-{split}-{tag or beam<N>}.json`` (``{pipeline}-{split}-...`` for another
    ``pipeline`` than the run's, e.g. ``caption_mixed``). The CAM, the captioner and the datastore's
    search run on ``device`` (``auto``: CUDA when available).
    """
    run = Path(run)
    device = resolve(device)
    model, vocab, config, store = load_captioner(run, device)
    options = DecodeOptions(**{**config["decode"], "beam": beam, **(decode or {})})
    loaded = load_split(config, vocab, split, data_dir, limit, progress, device, pipeline)
    with CaptionScorer() as scorer:
        metrics, per_item, predictions = score_split(model, vocab, store, loaded, options, config["lang"], scorer)
    name = f"{split}-{tag or f'beam{beam}'}"
    if pipeline not in (None, config.get("pipeline", "caption")):
        name = f"{pipeline}-{name}"
    write_predictions(run, name, [Prediction(int(k), predictions[k], refs)
                                  for k, refs in zip(loaded.keys, loaded.data.references, strict=True)])
    write_metrics(run, name, metrics, {metric: {int(k): v for k, v in scores.items()}
                                       for metric, scores in per_item.items()})
    return metrics


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (scikit-learn's, ties averaged); NaN when one class is absent."""
    if labels.all() or not labels.any():
        return float("nan")
    return float(roc_auc_score(labels, scores))
