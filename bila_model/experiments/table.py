"""The paper's Table 1 on our data: five methods, the paper's CAM and reference rows, over seeds, chosen on val.

What it trains and tests (the runs ``runs/NAME-seedS`` of every kind, the rows) is defined in
`bila_model.experiments.table_spec`; the jobs run in `bila_model.experiments.jobs`' pool, the
statistics are `bila_model.experiments.stats` and the Markdown `bila_model.experiments.table_markdown`.

Stages, each cached in its run folders or in ``out``, so that an interrupted table continues where
it stopped (re-run the same command; SIGTERM stops it as Ctrl-C does, workers included):

1. Train: every run, ``jobs`` at a time, one thread each (on a small CPU two one-thread jobs train
   ~1.5x faster than one two-thread job), a seed's CAM first and each captioner once the CAM it reads
   is trained (`_train_in_order`); or, with ``ray``, as Ray tasks across a cluster
   (`bila_model.experiments.jobs.RayJobs`): the same job functions either way.
2. Sweep on the whole validation split of caption (a 200-episode subset chose noise): the NNCM's
   lambda x temperature x beam, then k, on the first seed's NNFCM (``sweep-knn.json``), then greedy vs
   beam 3 for every main row on its first-seed run (``sweep.json``). The generalisation rows decode
   as the full model was chosen (their pipelines' validation splits are not swept).
3. Test: every row x seed on its pipeline's test split (``metrics-test-table-ROW.json`` in each run).
4. Reference rows: the base rates (`bila_model.experiments.base_rates`: captions that learn nothing,
   scored by the same code) on caption/test and caption_mixed/test (``base-rates-*.json``).
5. Aggregate: mean +- std over seeds, and the full model against every other main row on CIDEr-D
   and obstacle F1, paired over test episodes (scores averaged over seeds; bootstrap and Wilcoxon
   signed-rank) and over seeds (paired t-test of the seeds' scores: the per-episode tests ignore
   that seeds vary). Writes ``table1.md`` (only numbers computed here) and ``table1.json``, with
   `knn_diagnosis` (what the datastore adds, teacher-forced on validation), the run time of the jobs
   per kind of run (summed from the runs' records) and the wall time of each stage (summed over the
   sessions that did its work, ``stage-seconds.json``): a re-run over cached stages writes the same table.
6. ``error_analysis.md`` and ``figures/`` of the first seed's runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, as_completed, wait
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from bila_model.evaluate import EvalSplit, evaluate, load_split, score_split
from bila_model.experiments.base_rates import base_rates, write_base_rates
from bila_model.experiments.jobs import Pool, job_pool, slots
from bila_model.experiments.stats import aggregate
from bila_model.experiments.table_markdown import write_table
from bila_model.experiments.table_spec import (
    COLLISION_ROW,
    FULL,
    LANG,
    MAIN_ROWS,
    METHOD_ROWS,
    METRICS,
    REFERENCES,
    CamKind,
    CaptionerKind,
    Kind,
    Row,
    TableSpec,
    check_splits,
    finished,
    train_options,
)
from bila_model.inputs import batches, captioner_batch
from bila_model.models import KNN_METHODS, CamConfig
from bila_model.models.decode import DecodeOptions
from bila_model.runs import load_captioner
from bila_model.train import train_cam, train_captioner
from bila_sim import DatasetDir
from bila_sim.data import Metrics, read_metrics, read_predictions
from bila_sim.files import write_text

SWEEP_LAMBDA = (0.1, 0.25, 0.5, 0.75)
SWEEP_TEMPERATURE = (1.0, 10.0, 100.0, 1000.0)
SWEEP_K = (16, 64, 128, 256)
SWEEP_BEAM = (1, 3)
SWEEP_PIPELINE = "caption"
"""The sweep decodes this pipeline's whole validation split."""


# ---- the jobs, in worker processes or Ray tasks -------------------------------------------
def _train_job(spec: TableSpec, kind: Kind, seed: int) -> None:
    """Train (or resume) one run; its CAM, if it reads one, is trained already."""
    run = spec.run(kind.name, seed)
    if isinstance(kind, CamKind):
        train_cam(spec.data, run, train_options(spec, seed), progress=False, cam_config=CamConfig(mode=kind.mode),
                  split=kind.split)
        return
    cam = None if kind.cam is None else spec.run(kind.cam, seed)
    train_captioner(spec.data, cam, run, train_options(spec, seed), kind.method, LANG, progress=False,
                    pipeline=kind.pipeline)


def _test_job(spec: TableSpec, row: Row, seed: int, decode: dict, beam: int) -> tuple[Row, int, dict]:
    metrics = evaluate(spec.run(row.trained, seed), "test", beam=beam, decode=decode, tag=f"table-{row.name}",
                       progress=False)
    return row, seed, metrics


def _for_jobs(spec: TableSpec) -> TableSpec:
    """The spec the jobs are given: on Ray with absolute paths, so that a worker's working folder (on
    another node, another one) does not matter."""
    if spec.ray is None:
        return spec
    return dataclasses.replace(spec, **{k: str(Path(getattr(spec, k)).resolve()) for k in ("data", "runs", "out")})


@contextmanager
def _stage_clock(spec: TableSpec, stage: str) -> Iterator[None]:
    """Adds the wall time of a stage at work to ``stage-seconds.json``, an interrupted session's too: what
    the stage took over every session of a resumed table. A stage that is cached does not enter this."""
    start = time.perf_counter()
    try:
        yield
    finally:
        path = Path(spec.out) / "stage-seconds.json"
        seconds = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
        seconds[stage] = seconds.get(stage, 0.0) + time.perf_counter() - start
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(seconds, indent=1) + "\n")


# ---- stage 1: training --------------------------------------------------------------------
def _reads(kind: Kind, seed: int) -> tuple[str, int] | None:
    """The run a job waits for: the same seed's CAM that a captioner reads."""
    return (kind.cam, seed) if isinstance(kind, CaptionerKind) and kind.cam is not None else None


def _train_in_order(pool: Pool, slots: int, spec: TableSpec,
                    todo: list[tuple[Kind, int]]) -> Iterator[tuple[Kind, int]]:
    """Train ``todo`` (listed in order of priority), at most ``slots`` at once, each captioner once the CAM
    it reads is trained; yields each job as it finishes. A job is handed to the pool only when it may
    start, so the pool never holds a captioner whose CAM is still training, and the first ready job in
    the list goes first (a seed's runs before the next seed's wherever they can start, not every CAM
    first). Every CAM a captioner reads is in ``todo`` or finished, so some job is always ready or running."""
    waiting = list(todo)
    running: dict[Future, tuple[Kind, int]] = {}
    unfinished = {(kind.name, seed) for kind, seed in todo}
    while waiting or running:
        ready = [job for job in waiting if _reads(*job) not in unfinished]
        for job in ready[:slots - len(running)]:
            waiting.remove(job)
            running[pool.submit(_train_job, spec, *job)] = job
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for future in done:
            kind, seed = running.pop(future)
            future.result()  # a failed job stops the table: its error is raised here
            unfinished.discard((kind.name, seed))
            yield kind, seed


def to_train(spec: TableSpec) -> list[tuple[Kind, int]]:
    """Every (kind, seed) run the table needs that is not finished yet, a seed's runs before the next's."""
    return [(kind, seed) for seed in spec.seeds for kind in spec.kinds
            if seed in spec.seeds_for(kind) and finished(spec, kind, seed) is None]


def train_all(spec: TableSpec) -> None:
    """Stage 1: every run of the spec's kinds x seeds, skipping the finished ones."""
    todo = to_train(spec)
    if not todo:
        return
    with (_stage_clock(spec, "train"), job_pool(spec.jobs, spec.ray) as pool,
          tqdm(total=len(todo), desc="train", unit="run") as bar):
        for kind, seed in _train_in_order(pool, slots(pool, spec.jobs), _for_jobs(spec), todo):
            bar.update()
            done = finished(spec, kind, seed)
            tqdm.write(f"{kind.name} seed {seed}: best epoch {done['best_epoch']} of {done['epochs']}, "
                       f"{done['train_seconds'] / 60:.1f} min ({done['stopped']})")


# ---- stage 2: the sweep on validation -----------------------------------------------------
class _ValScorer:
    """Decodes the validation episodes with any main row's first-seed run and options, and keeps every
    row scored, keyed by row, options, episodes and the run's weights (a retrained run is scored again;
    rows of an older sweep, on fewer episodes, are not reused). The split is loaded once per input a run
    reads (a CAM run, or none: the images): each first-seed captioner reads ``cam``, ``cam-paper`` or
    nothing; the vocabulary is the same for all, built from the same references."""

    def __init__(self, spec: TableSpec, scorer) -> None:
        self.spec, self.scorer = spec, scorer
        self.path = Path(spec.out) / "sweep-rows.json"  # every decoding scored so far: a sweep resumes
        self.rows = json.loads(self.path.read_text(encoding="utf-8")) if self.path.exists() else []
        self.episodes = len(DatasetDir(spec.data).splits()[SWEEP_PIPELINE]["val"])
        self.weights: dict[str, str] = {}  # row -> `weights_id` of its first-seed run
        self.loaded: dict[str, tuple] = {}  # row -> its first-seed run (model, vocab, config, datastore)
        self.splits: dict[str | None, EvalSplit] = {}  # the CAM run read (None: none) -> the val split through it

    def __call__(self, row: Row, options: DecodeOptions) -> float:
        run = self.spec.run(row.trained, self.spec.seeds[0])
        if row.name not in self.weights:
            self.weights[row.name] = weights_id(run)
        made = {"row": row.name, "weights": self.weights[row.name], "episodes": self.episodes, **asdict(options)}
        for scored in self.rows:
            if all(scored.get(k) == v for k, v in made.items()):
                return scored["CIDEr-D"]
        if row.name not in self.loaded:
            self.loaded[row.name] = load_captioner(run)
        model, vocab, config, store = self.loaded[row.name]
        if config["cam_run"] not in self.splits:
            self.splits[config["cam_run"]] = load_split(config, vocab, "val", progress=False)
        metrics, _, _ = score_split(model, vocab, store, self.splits[config["cam_run"]], options, LANG, self.scorer)
        self.rows.append({**made, **{k: metrics[k] for k in METRICS}})
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_text(self.path, json.dumps(self.rows, indent=1) + "\n")
        tqdm.write(f"val {row.name} {options}: CIDEr-D {metrics['CIDEr-D']:.2f}")
        return metrics["CIDEr-D"]


def _selected_on(spec: TableSpec) -> str:
    """What the sweep chose on: recorded in ``sweep.json``, and a sweep made on other episodes is run again."""
    episodes = len(DatasetDir(spec.data).splits()[SWEEP_PIPELINE]["val"])
    return f"all {episodes} {SWEEP_PIPELINE}/val episodes, seed {spec.seeds[0]}'s runs, CIDEr-D"


def sweep_knn(spec: TableSpec) -> dict:
    """Stage 2a: the NNCM's lambda x temperature x beam (k = 64), then k, on the first seed's NNFCM,
    on the validation split; cached in ``sweep-knn.json``. Needs only that one run.

    The beam is in the grid because the datastore and beam search interact: on our data kNN mixing
    helps greedy decoding much more than beam decoding, so choosing lambda greedily and the beam after
    would pick a lambda tuned for a decoder the table does not use.
    """
    from bila_model.metrics import CaptionScorer

    path = Path(spec.out) / "sweep-knn.json"
    grid = {"lam": list(SWEEP_LAMBDA), "temperature": list(SWEEP_TEMPERATURE), "beam": list(SWEEP_BEAM),
            "k": list(SWEEP_K)}
    selected_on = _selected_on(spec)
    cached = _cached(path, grid=grid, weights=weights_id(spec.run(FULL.trained, spec.seeds[0])),
                     selected_on=selected_on)
    if cached is not None:
        return cached
    with _stage_clock(spec, "sweep"), CaptionScorer() as scorer:
        score = _ValScorer(spec, scorer)
        options = [DecodeOptions(lam=lam, temperature=t, beam=b)
                   for b in SWEEP_BEAM for lam in SWEEP_LAMBDA for t in SWEEP_TEMPERATURE]
        best = max(tqdm(options, desc="sweep lambda x T x beam"), key=lambda o: score(FULL, o))
        by_k = {k: score(FULL, dataclasses.replace(best, k=k)) for k in SWEEP_K}
        best = dataclasses.replace(best, k=max(by_k, key=lambda k: (by_k[k], k == best.k)))
    chosen = {"knn": {"lam": best.lam, "temperature": best.temperature, "k": best.k}, "beam": best.beam,
              "grid": grid, "weights": score.weights[FULL.name], "rows": score.rows, "selected_on": selected_on}
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(chosen, indent=1) + "\n")
    return chosen


def sweep(spec: TableSpec) -> dict:
    """Stage 2: `sweep_knn`, then greedy vs beam 3 for each main row on its first-seed run (validation
    split, CIDEr-D); cached in ``sweep.json``."""
    from bila_model.metrics import CaptionScorer

    path = Path(spec.out) / "sweep.json"
    knn = sweep_knn(spec)
    weights = {row.name: weights_id(spec.run(row.trained, spec.seeds[0])) for row in MAIN_ROWS}
    cached = _cached(path, knn=knn["knn"], grid=knn["grid"], beams=list(SWEEP_BEAM), weights=weights,
                     selected_on=knn["selected_on"])
    if cached is not None:
        return cached
    beams = {}
    with _stage_clock(spec, "sweep"), CaptionScorer() as scorer:
        score = _ValScorer(spec, scorer)
        for row in MAIN_ROWS:
            by_beam = {b: score(row, DecodeOptions(**_decode_for(row.method, knn["knn"]), beam=b)) for b in SWEEP_BEAM}
            beams[row.name] = max(by_beam, key=lambda b: (by_beam[b], -b))
    chosen = {"knn": knn["knn"], "grid": knn["grid"], "beams": list(SWEEP_BEAM), "beam": beams, "weights": weights,
              "rows": score.rows, "selected_on": knn["selected_on"]}
    write_text(path, json.dumps(chosen, indent=1) + "\n")
    return chosen


def weights_id(run: Path) -> str:
    """A short hash of a run's ``best.pt``: what was scored with a run stays valid while it is unchanged."""
    return hashlib.sha256((run / "best.pt").read_bytes()).hexdigest()[:16]


def _cached(path: Path, **made_with) -> dict | None:
    """The stage's cached result, or None when it is missing or was made with other settings (a
    changed grid or choice re-runs the stage; the decodings already scored are kept)."""
    if not path.exists():
        return None
    cached = json.loads(path.read_text(encoding="utf-8"))
    return cached if all(cached.get(k) == v for k, v in made_with.items()) else None


def _decode_for(method: str, knn: dict) -> dict:
    """The NNCM options a method decodes with: the chosen ones, or none (lambda 0 and the defaults, so that
    a new kNN choice leaves the other methods' cached results valid)."""
    if method in KNN_METHODS:
        return dict(knn)
    return {"lam": 0.0, "temperature": DecodeOptions.temperature, "k": DecodeOptions.k}


def _beam_for(row: Row, chosen: dict) -> int:
    """A main row's beam as swept; a generalisation row's is the full model's (its pipeline's validation
    split is not swept)."""
    return chosen["beam"][row.name if row in MAIN_ROWS else FULL.name]


# ---- stage 3: test ------------------------------------------------------------------------
def test_all(spec: TableSpec, chosen: dict) -> dict[tuple[str, int], Metrics]:
    """Stage 3: every row x seed on its pipeline's test split with the chosen options (cached per run);
    keyed by (row name, seed)."""
    results, todo = {}, []
    for seed in spec.seeds:
        for row in [r for r in spec.rows if seed in spec.seeds_for(r)]:
            decode, beam = _decode_for(row.method, chosen["knn"]), _beam_for(row, chosen)
            cached = read_metrics(spec.run(row.trained, seed), f"test-table-{row.name}")
            if cached is not None and cached.corpus["beam"] == beam and all(
                    cached.corpus[k] == v for k, v in decode.items()):
                results[row.name, seed] = cached
                continue
            todo.append((row, seed, decode, beam))
    if todo:
        with (_stage_clock(spec, "test"), job_pool(spec.jobs, spec.ray) as pool,
              tqdm(total=len(todo), desc="test", unit="run") as bar):
            for future in as_completed([pool.submit(_test_job, _for_jobs(spec), *job) for job in todo]):
                row, seed, _ = future.result()
                bar.update()
                results[row.name, seed] = read_metrics(spec.run(row.trained, seed), f"test-table-{row.name}")
    return results


# ---- stage 4: reference rows --------------------------------------------------------------
def references(spec: TableSpec, pipeline: str) -> dict:
    """Stage 4: the `REFERENCES` rows' metrics on ``pipeline``/test, from
    `bila_model.experiments.base_rates.base_rates` (cached in ``base-rates-PIPELINE-test.json``, the file
    ``bila-model base-rates`` writes), with the number of episodes."""
    path = Path(spec.out) / f"base-rates-{pipeline}-test.json"
    result = _cached(path, data=str(Path(spec.data).resolve()))
    if result is None:
        with _stage_clock(spec, "base rates"):
            result = base_rates(spec.data, pipeline, "test", progress=False)
            write_base_rates(result, spec.out)
    scores = result["scores"][LANG]
    return {"episodes": result["episodes"],
            "rows": {ref: {k: scores[ref][k] for k in METRICS} for ref in REFERENCES}}


def knn_diagnosis(spec: TableSpec, knn: dict) -> dict:
    """What the datastore knows: teacher-forced next-token accuracy and NLL on the whole validation
    split (first reference) of the model alone, of p_knn alone and of the chosen mix, and how often
    the gold token is among the neighbours' values. Cached in ``diagnosis.json``."""
    import torch
    from torch.nn import functional as F

    from bila_model.models.knn import knn_distribution, mix_log_probs
    from bila_model.vocab import PAD

    path = Path(spec.out) / "diagnosis.json"
    weights = weights_id(spec.run(FULL.trained, spec.seeds[0]))
    cached = _cached(path, knn=knn, weights=weights, selected_on=_selected_on(spec))
    if cached is not None:
        return cached
    with _stage_clock(spec, "diagnosis"):
        model, vocab, config, store = load_captioner(spec.run(FULL.trained, spec.seeds[0]))
        split = load_split(config, vocab, "val", progress=False)
        sums = dict.fromkeys(("tokens", "acc_model", "acc_knn", "acc_mix", "nll_model", "nll_mix", "gold_in_knn"),
                             0.0)
        with torch.no_grad():
            for rows in batches(len(split.data.index), 32, None):
                batch = captioner_batch(split.data, rows)
                logits, z = model.decode(model.encode(batch), batch["tokens"][:, :-1])
                gold = batch["tokens"][:, 1:]
                keep = gold != PAD
                log_p, gold = F.log_softmax(logits[keep], dim=-1), gold[keep]
                dist, values = store.search(z[keep], knn["k"])
                p_knn = knn_distribution(dist, values, store.vocab_size, knn["temperature"])
                mix = mix_log_probs(log_p, p_knn, knn["lam"])
                pick = gold[:, None]
                sums["tokens"] += len(gold)
                sums["acc_model"] += float((log_p.argmax(-1) == gold).sum())
                sums["acc_knn"] += float((p_knn.argmax(-1) == gold).sum())
                sums["acc_mix"] += float((mix.argmax(-1) == gold).sum())
                sums["nll_model"] -= float(log_p.gather(1, pick).sum())
                sums["nll_mix"] -= float(mix.gather(1, pick).sum())
                sums["gold_in_knn"] += float((values == pick).any(1).sum())
    n = sums.pop("tokens")
    result = {"tokens": int(n), **{k: v / n for k, v in sums.items()}, "knn": knn, "weights": weights,
              "selected_on": _selected_on(spec)}
    write_text(path, json.dumps(result, indent=1) + "\n")
    return result


# ---- stage 6 and the whole table -------------------------------------------------------------
def write_figures(spec: TableSpec, n_best: int = 3, n_worst: int = 3) -> None:
    """``error_analysis.md`` of the full model's 50 lowest-CIDEr-D test episodes (first seed), and
    qualitative figures of the first seed's runs of the paper's methods in ``figures/`` (with its CAM's map)."""
    from bila_model.experiments.analysis import run_error_analysis, write_error_analysis
    from bila_model.experiments.figures import figures_for_runs

    seed = spec.seeds[0]
    full = spec.run(FULL.trained, seed)
    n = min(50, len(read_predictions(full, f"test-table-{FULL.name}")))
    write_error_analysis(run_error_analysis(full, f"test-table-{FULL.name}", n, spec.data), spec.out)
    figures = Path(spec.out) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for old in figures.glob("episode-*.png"):  # the episodes shown change with the runs
        old.unlink()
    figures_for_runs(spec.data, spec.run("cam", seed), {row.label: spec.run(row.trained, seed) for row in METHOD_ROWS},
                     FULL.label, figures, {row.label: f"test-table-{row.name}" for row in METHOD_ROWS}, n_best, n_worst)


def _timing(spec: TableSpec, results: dict[tuple[str, int], Metrics]) -> dict:
    """The jobs' run times, summed from the runs' records (so a re-run over cached runs reports the same),
    and each stage's wall time (`_stage_clock`)."""
    path = Path(spec.out) / "stage-seconds.json"
    stages = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    return {"train_hours": {k.name: sum(finished(spec, k, s)["train_seconds"] for s in spec.seeds_for(k)) / 3600
                            for k in spec.kinds},
            "test_hours": sum(r.corpus["decode_seconds"] for r in results.values()) / 3600,
            "stage_hours": {stage: seconds / 3600 for stage, seconds in stages.items()}}


def make_table(spec: TableSpec) -> Path:
    """All stages; each skips what is already done."""
    check_splits(spec)
    train_all(spec)
    chosen = sweep(spec)
    results = test_all(spec, chosen)
    summary = aggregate(spec, results)
    pipelines = (FULL.pipeline, COLLISION_ROW.pipeline) if spec.generalisation else (FULL.pipeline,)
    summary["references"] = {f"{p}/test": references(spec, p) for p in pipelines}
    summary["diagnosis"] = knn_diagnosis(spec, chosen["knn"])
    write_figures(spec)
    return write_table(spec, summary, chosen, _timing(spec, results))
