"""Runs: train the CAM, train a captioner on the frozen CAM, build the datastore, evaluate, caption.

A run is a folder: ``config.json`` (what it is and how it was made), ``best.pt``
(state dict of the selected epoch), ``last.pt`` (for resuming), ``log.csv``,
``curves.png``, and for captioners ``vocab.json`` and ``datastore.pt``.

Why the captioner trains on cached features: the CAM's encoders are trained
once, on every episode, and frozen; their outputs (the destination feature map,
the attention map, the target feature map) are computed once per episode, so a
captioner run only trains the transformer (DESIGN: a table of 25 runs must fit
in a working day on 2 cores).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.nn import functional as F

from bila_model.baselines import RFCM, SAT
from bila_model.cam import CamConfig, CollisionAttentionModel
from bila_model.data import (
    BOS,
    IMAGE_SIZE,
    PAD,
    EpisodeArrays,
    Vocabulary,
    box_code,
    image_tensors,
    load_arrays,
    tokenize,
)
from bila_model.decode import DecodeOptions, generate
from bila_model.knn import Datastore, DatastoreBuilder
from bila_model.nnfcm import NNFCM, CaptionerConfig, CaptionModel, encode_batch
from bila_model.training import TrainOptions, batches, fit, load_weights
from bila_sim.dataset import DatasetDir

if TYPE_CHECKING:
    from bila_model.metrics import CaptionScorer

METHODS = ("nnfcm", "nnfcm-no-nncm", "nnfcm-no-cam", "rfcm", "sat")
"""Captioners: the full model, its two ablations, and the paper's two baselines."""
KNN_METHODS = ("nnfcm", "nnfcm-no-cam")
"""Methods that decode with the NNCM's datastore (``nnfcm-no-nncm`` is NNFCM with lambda = 0)."""


class RunError(ValueError):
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


def _load_best(model: torch.nn.Module, run: Path) -> None:
    """The run's best epoch into ``model`` (a run made by another code version fails in one line)."""
    load_weights(model, torch.load(run / "best.pt", weights_only=True), run / "best.pt")


def _write_config(run: Path, config: dict) -> None:
    path = run / "config.json"
    if path.exists():
        old = json.loads(path.read_text(encoding="utf-8"))
        if {k: v for k, v in old.items() if k != "status"} != {k: v for k, v in config.items() if k != "status"}:
            raise RunError(f"{run} holds a run with another configuration; use a new --out folder")
    run.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(config, indent=1, sort_keys=True) + "\n", encoding="utf-8")


def _limit(indices: list[int], limit: int | None) -> list[int]:
    return indices if limit is None else indices[:limit]


# ---- CAM --------------------------------------------------------------------------------
def train_cam(data_dir: str | Path, run: str | Path, options: TrainOptions, limit: int | None = None,
              progress: bool = True) -> dict:
    """Train the CAM on the ``cam`` split (every episode); returns its test metrics."""
    run = Path(run)
    splits = DatasetDir(data_dir).splits()["cam"]
    parts = {p: _limit(splits[p], limit) for p in ("train", "val", "test")}
    config = {"kind": "cam", "data": str(Path(data_dir).resolve()), "cam": CamConfig().to_dict(),
              "train": asdict(options), "limit": limit, "image_size": IMAGE_SIZE}
    _write_config(run, config)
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
    _load_best(model, run)
    model.eval()
    with torch.no_grad():
        metrics = cam_metrics(model, arrays, rows["test"], options.batch_size)
    (run / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n", encoding="utf-8")
    return metrics


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve by the rank-sum (Mann-Whitney) formula, ties averaged."""
    pos, neg = labels.sum(), (~labels).sum()
    if pos == 0 or neg == 0:
        return float("nan")
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    i = 0
    while i < len(scores):
        j = i
        while j + 1 < len(scores) and sorted_scores[j + 1] == sorted_scores[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[labels].sum() - pos * (pos + 1) / 2) / (pos * neg))


def collided_mask(arrays: EpisodeArrays, row: int, size: int) -> np.ndarray:
    """Pixels (at ``size``) of the obstacles the episode's outcomes say were touched."""
    k = int(arrays.index[row])
    oc = arrays.outcomes[k]
    touched = {o for kind, s, o in zip(oc["kind"], oc["subject"], oc["object"], strict=True)
               if kind in ("hit", "lands_on", "knocks") and o >= 5}
    seg = arrays.segmentation[row]
    mask = np.isin(seg, list(touched)).astype(np.float32)
    n = seg.shape[0] // size
    return mask.reshape(size, n, size, n).mean(axis=(1, 3))


def cam_metrics(model: CollisionAttentionModel, arrays: EpisodeArrays, rows: np.ndarray,
                batch_size: int) -> dict[str, float]:
    """Loss, accuracy, F1, AUROC, and the attention mass on the truly collided objects."""
    losses, probs, masses = [], [], []
    for r in batches(len(rows), batch_size, None):
        batch = image_tensors(arrays, rows[r])
        out = model(batch["rgbd"], batch["placement"], batch["target"])
        label = torch.from_numpy(arrays.collision[rows[r]])
        losses.append(float(model.loss(out, label)) * len(r))
        probs.append(torch.sigmoid(out.logit).numpy())
        attention = out.attention.numpy()
        for a, row in zip(attention, rows[r], strict=True):
            if arrays.collision[row]:
                m = collided_mask(arrays, row, a.shape[0])
                if m.sum() > 0:
                    masses.append(float((a * m).sum() / max(a.sum(), 1e-9)))
    p = np.concatenate(probs)
    y = arrays.collision[rows].astype(bool)
    pred = p >= 0.5
    tp, fp, fn = (pred & y).sum(), (pred & ~y).sum(), (~pred & y).sum()
    return {"loss": float(sum(losses) / len(rows)), "accuracy": float((pred == y).mean()),
            "f1": float(2 * tp / max(2 * tp + fp + fn, 1)), "auroc": auroc(p, y),
            "attention_on_collided": float(np.mean(masses)) if masses else float("nan")}


def load_cam(run: str | Path) -> tuple[CollisionAttentionModel, dict]:
    config = read_run(run, "cam")
    model = CollisionAttentionModel(CamConfig(**config["cam"]))
    _load_best(model, Path(run))
    return model.eval(), config


# ---- features ---------------------------------------------------------------------------
@torch.no_grad()
def cam_features(cam: CollisionAttentionModel, arrays: EpisodeArrays, rows: np.ndarray,
                 batch_size: int = 64) -> dict[str, torch.Tensor]:
    """The frozen CAM's outputs the captioner reads, for ``rows`` (float16 in memory)."""
    out: dict[str, list] = {k: [] for k in ("features", "attention", "target_map", "placement")}
    for r in batches(len(rows), batch_size, None):
        batch = image_tensors(arrays, rows[r])
        o = cam(batch["rgbd"], batch["placement"], batch["target"])
        out["features"].append(o.features.half())
        out["attention"].append(o.attention.half())
        out["target_map"].append(o.target_map.half())
        out["placement"].append(F.adaptive_avg_pool2d(batch["placement"], o.attention.shape[-1])[:, 0].half())
    return {k: torch.cat(v) for k, v in out.items()}


# ---- captioner --------------------------------------------------------------------------
@dataclass
class CaptionData:
    """Everything a captioner needs of one split, in episode order."""

    index: list[int]
    features: dict[str, torch.Tensor]
    boxes: torch.Tensor
    box_code: torch.Tensor
    box_mask: torch.Tensor
    references: list[list[str]]
    tokens: list[list[list[int]]]


def caption_data(arrays: EpisodeArrays, cam: CollisionAttentionModel, indices: list[int], vocab: Vocabulary,
                 lang: str) -> CaptionData:
    rows = arrays.rows(indices)
    refs = [arrays.captions[int(arrays.index[r])][lang] for r in rows]
    boxes = arrays.boxes[rows]
    return CaptionData(
        indices, cam_features(cam, arrays, rows), torch.from_numpy(boxes),
        torch.from_numpy(np.stack([box_code(b, IMAGE_SIZE) for b in boxes])),
        torch.from_numpy(arrays.box_mask[rows]), refs,
        [[vocab.encode(tokenize(t, lang)) for t in episode_refs] for episode_refs in refs])


def _pad(sequences: list[list[int]]) -> torch.Tensor:
    width = max(len(s) for s in sequences)
    return torch.tensor([s + [PAD] * (width - len(s)) for s in sequences], dtype=torch.long)


def captioner_batch(data: CaptionData, rows: np.ndarray, choice: list[int] | None = None) -> dict[str, torch.Tensor]:
    """A batch of ``rows``: reference ``choice[i]`` of each (default the first)."""
    picks = choice or [0] * len(rows)
    batch = {k: v[rows].float() for k, v in data.features.items()}
    batch.update(boxes=data.boxes[rows], box_code=data.box_code[rows], box_mask=data.box_mask[rows],
                 tokens=_pad([data.tokens[r][c] if data.tokens[r] else [BOS]  # no references: a live scene
                              for r, c in zip(rows, picks, strict=True)]))
    return batch


def check_method(method: str) -> None:
    if method not in METHODS:
        raise RunError(f"unknown method {method!r}; valid methods are: {', '.join(METHODS)}")


def build_captioner(method: str, config: CaptionerConfig) -> CaptionModel:
    """The model of ``method``: all share `encode` / `decode` / `forward` (see `bila_model.baselines`)."""
    check_method(method)
    if method == "rfcm":
        return RFCM(config)
    if method == "sat":
        return SAT(config)
    return NNFCM(dataclasses.replace(config, use_cam=method != "nnfcm-no-cam"))


def train_captioner(data_dir: str | Path, cam_run: str | Path, run: str | Path, options: TrainOptions,
                    method: str = "nnfcm", lang: str = "en", limit: int | None = None,
                    progress: bool = True) -> dict:
    """Train a captioner on the ``caption`` split with the frozen CAM; build its datastore."""
    check_method(method)  # before any work
    run = Path(run)
    cam, cam_config = load_cam(cam_run)
    splits = DatasetDir(data_dir).splits()["caption"]
    parts = {p: _limit(splits[p], limit) for p in ("train", "val", "test")}
    arrays = load_arrays(data_dir, sorted(set().union(*parts.values())), progress=progress)
    train_refs = [tokenize(t, lang) for k in parts["train"] for t in arrays.captions[k][lang]]
    vocab = Vocabulary.build(train_refs)
    model = build_captioner(method, CaptionerConfig(vocab_size=len(vocab)))
    model_config = model.config
    config = {"kind": "captioner", "method": method, "lang": lang, "data": str(Path(data_dir).resolve()),
              "cam_run": str(Path(cam_run).resolve()), "model": model_config.to_dict(), "train": asdict(options),
              "limit": limit, "decode": asdict(DecodeOptions(lam=0.25 if method in KNN_METHODS else 0.0))}
    _write_config(run, config)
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
    _load_best(model, run)
    model.eval()
    if method in KNN_METHODS:
        build_datastore(model, data["train"]).save(run / "datastore.pt")
    return finished_run(run, method)


def finished_run(run: Path, method: str) -> dict | None:
    """The summary of a finished captioner run (training stopped, datastore built), else None."""
    if not (run / "history.json").exists() or (method in KNN_METHODS and not (run / "datastore.pt").exists()):
        return None
    history = json.loads((run / "history.json").read_text(encoding="utf-8"))
    return {"best_epoch": history["best_epoch"], "best_val": history["best_val"], "stopped": history["stopped"],
            "epochs": len(history["epochs"]), "train_seconds": sum(e["seconds"] for e in history["epochs"])}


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


def load_captioner(run: str | Path) -> tuple[CaptionModel, Vocabulary, dict, Datastore | None]:
    config = read_run(run, "captioner")
    vocab = Vocabulary.from_json((Path(run) / "vocab.json").read_text(encoding="utf-8"))
    model = build_captioner(config["method"], CaptionerConfig(**config["model"]))
    _load_best(model, Path(run))
    store_path = Path(run) / "datastore.pt"
    store = Datastore.load(store_path) if store_path.exists() else None
    return model.eval(), vocab, config, store


def predict(model: CaptionModel, vocab: Vocabulary, data: CaptionData, options: DecodeOptions,
            store: Datastore | None, lang: str, batch_size: int = 32) -> list[str]:
    """Decoded sentences for every episode of ``data``."""
    out = []
    for r in batches(len(data.index), batch_size, None):
        enc = encode_batch(model, captioner_batch(data, r))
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
               limit: int | None = None, progress: bool = True) -> EvalSplit:
    """``split`` of the run's caption split (or of ``data_dir``), through the run's frozen CAM."""
    from bila_model.metrics import GroundTruth
    from bila_sim.events import Outcome

    data_dir = data_dir or config["data"]
    cam, _ = load_cam(config["cam_run"])
    indices = _limit(DatasetDir(data_dir).splits()["caption"][split], limit if limit is not None else config["limit"])
    arrays = load_arrays(data_dir, indices, progress=progress)
    truth = {}
    for k in indices:
        oc = arrays.outcomes[k]
        outcomes = [Outcome(*o) for o in zip(oc["kind"], oc["subject"], oc["object"], oc["step"], oc["cause"],
                                             strict=True)]
        truth[str(k)] = GroundTruth(outcomes, arrays.names[k], bool(arrays.collision[arrays.rows([k])[0]]))
    return EvalSplit(split, caption_data(arrays, cam, indices, vocab, config["lang"]), truth)


def score_split(model: CaptionModel, vocab: Vocabulary, store: Datastore | None, split: EvalSplit,
                options: DecodeOptions, lang: str, scorer: CaptionScorer) -> tuple[dict, dict, dict[str, str]]:
    """Decode ``split`` and score it: corpus metrics, per-episode scores and the predictions.

    The n-gram metrics come from pycocoevalcap over the whole split in one call
    (``scorer``); the grounded accuracies
    from the episodes' outcome records.
    """
    from bila_model.metrics import grounded_scores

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
             tag: str | None = None) -> dict:
    """Decode ``split`` with a captioner run and score it; writes predictions and metrics JSON.

    Decoding uses the run's options with ``beam`` and any of ``decode``'s
    (``lam``, ``temperature``, ``k``) instead; the files are named
    ``{predictions,metrics}-{split}-{tag or beam<N>}.json``.
    """
    from bila_model.metrics import CaptionScorer

    run = Path(run)
    model, vocab, config, store = load_captioner(run)
    options = DecodeOptions(**{**config["decode"], "beam": beam, **(decode or {})})
    loaded = load_split(config, vocab, split, data_dir, limit, progress)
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
