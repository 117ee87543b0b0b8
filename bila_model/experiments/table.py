"""The paper's Table 1 on our data: five methods, the paper's CAM and reference rows, over seeds, chosen on val.

Every seed trains its own CAM, so that the spread over seeds includes the CAM's. The runs are
``runs/NAME-seedS`` (`KINDS`):

* ``cam`` (supervised: its map and obstacle heads learn what the simulator says is touched) and
  ``cam-paper`` (PonNet's unsupervised attention branch, the paper's);
* the captioners ``nnfcm``, ``rfcm`` and ``sat`` on the seed's ``cam``, ``nnfcm-no-cam`` on no CAM at all
  (the images themselves) and ``nnfcm-paper`` on the seed's ``cam-paper``. ``nnfcm-no-nncm`` trains
  exactly what ``nnfcm`` trains (only its decoding differs), so it is NNFCM's weights decoded with
  lambda = 0: the ablation isolates the NNCM;
* on the first ``generalisation_seeds`` seeds (one by default; none with 0): ``nnfcm-unseen_room`` and
  ``nnfcm-unseen_objects``, each on a CAM of its own CAM split (``cam-unseen_room``, ``cam-unseen_objects``:
  their test episodes, the held-out room and obstacle types, are no CAM's training images), and
  ``nnfcm-caption_mixed`` on the seed's ``cam``, tested where safe episodes make "is anything hit?" a
  question (`grounded_collision`). They are not compared with other rows, and each seed of them trains
  two more CAMs: on one 2-core machine five seeds of them would add about 4 hours to the table's 10.

Stages, each cached in its run folders or in ``out``, so that an interrupted table continues where
it stopped (re-run the same command; SIGTERM stops it as Ctrl-C does, workers included):

1. Train: every run, ``jobs`` at a time, one thread each (on a small CPU two one-thread jobs train
   ~1.5x faster than one two-thread job), a seed's CAM first and each captioner once the CAM it reads
   is trained (`_train_in_order`); or, with ``ray``, as Ray tasks across a cluster (`_RayJobs`): the
   same job functions either way.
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
import math
import os
import platform
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, as_completed, wait
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_model.data import batches, captioner_batch
from bila_model.evaluate import EvalSplit, evaluate, load_split, score_split
from bila_model.experiments.base_rates import base_rates, write_base_rates
from bila_model.metrics import HEADLINE_METRICS
from bila_model.models import KNN_METHODS, CamConfig
from bila_model.models.decode import DecodeOptions
from bila_model.runs import finished_run, load_captioner
from bila_model.train import TrainOptions, train_cam, train_captioner
from bila_sim import ConfigError, DatasetDir, MissingDependencyError
from bila_sim.data import PARTS, check_ray_address

LANG = "en"
"""The language every captioner of the table is trained, decoded and scored in."""
METRICS = HEADLINE_METRICS
TESTED = ("CIDEr-D", "grounded_obstacle_f1")
"""The metrics the full model is tested on against every other main row (the obstacle F1: the issue's headline)."""
SWEEP_LAMBDA = (0.1, 0.25, 0.5, 0.75)
SWEEP_TEMPERATURE = (1.0, 10.0, 100.0, 1000.0)
SWEEP_K = (16, 64, 128, 256)
SWEEP_BEAM = (1, 3)
SWEEP_PIPELINE = "caption"
"""The sweep decodes this pipeline's whole validation split."""
BOOTSTRAP = 10_000


# ---- what the table trains and tests ------------------------------------------------------
@dataclass(frozen=True)
class CamKind:
    """CAM runs ``runs/{name}-seed{s}``, one per seed."""

    name: str
    mode: str  # `CamConfig.mode`
    split: str  # the CAM split trained on (`bila_model.train.CAM_SPLITS`)


@dataclass(frozen=True)
class CaptionerKind:
    """Captioner runs ``runs/{name}-seed{s}``, each on the same seed's run of CAM kind ``cam`` (None: no CAM)."""

    name: str
    method: str
    pipeline: str  # the captioning split trained and tested on (`bila_sim.data.PIPELINES`)
    cam: str | None


Kind = CamKind | CaptionerKind

MAIN_KINDS: tuple[Kind, ...] = (
    CamKind("cam", "supervised", "cam"),
    CaptionerKind("nnfcm", "nnfcm", "caption", "cam"),
    CaptionerKind("nnfcm-no-cam", "nnfcm-no-cam", "caption", None),
    CaptionerKind("rfcm", "rfcm", "caption", "cam"),
    CaptionerKind("sat", "sat", "caption", "cam"),
    CamKind("cam-paper", "paper", "cam"),
    CaptionerKind("nnfcm-paper", "nnfcm", "caption", "cam-paper"),
)
"""A seed's runs of the main table, in the order they are trained (its CAM first)."""
GENERALISATION_KINDS: tuple[Kind, ...] = (
    CamKind("cam-unseen_room", "supervised", "cam_unseen_room"),
    CaptionerKind("nnfcm-unseen_room", "nnfcm", "unseen_room", "cam-unseen_room"),
    CamKind("cam-unseen_objects", "supervised", "cam_unseen_objects"),
    CaptionerKind("nnfcm-unseen_objects", "nnfcm", "unseen_objects", "cam-unseen_objects"),
    CaptionerKind("nnfcm-caption_mixed", "nnfcm", "caption_mixed", "cam"),
)
"""A seed's runs of the generalisation and collision rows (on ``TableSpec.generalisation_seeds`` seeds)."""
KINDS = {kind.name: kind for kind in (*MAIN_KINDS, *GENERALISATION_KINDS)}


@dataclass(frozen=True)
class Row:
    """A row of the table: the runs of captioner kind ``trained``, decoded as ``method`` decodes (the NNCM
    mixes in the datastore for `KNN_METHODS` only), on their pipeline's test split."""

    name: str  # its key in table1.json; each run's test metrics are in metrics-test-table-{name}.json
    label: str
    method: str
    trained: str

    @property
    def pipeline(self) -> str:
        return KINDS[self.trained].pipeline


METHOD_ROWS = (
    Row("nnfcm", "NNFCM (full)", "nnfcm", "nnfcm"),
    Row("nnfcm-no-nncm", "NNFCM w/o NNCM", "nnfcm-no-nncm", "nnfcm"),
    Row("nnfcm-no-cam", "NNFCM w/o CAM", "nnfcm-no-cam", "nnfcm-no-cam"),
    Row("rfcm", "RFCM", "rfcm", "rfcm"),
    Row("sat", "SAT", "sat", "sat"),
)
"""The paper's five methods (the figures show these: the CAM drawn is the seed's supervised one)."""
FULL = METHOD_ROWS[0]
MAIN_ROWS = (*METHOD_ROWS, Row("nnfcm-paper", "NNFCM (paper CAM)", "nnfcm", "nnfcm-paper"))
"""The rows of the main table: each is swept on validation and tested against the full model."""
GENERALISATION_ROWS = (
    Row("nnfcm-unseen_room", "NNFCM, unseen room", "nnfcm", "nnfcm-unseen_room"),
    Row("nnfcm-unseen_objects", "NNFCM, unseen obstacle types", "nnfcm", "nnfcm-unseen_objects"),
    Row("nnfcm-caption_mixed", "NNFCM, with safe episodes", "nnfcm", "nnfcm-caption_mixed"),
)
COLLISION_ROW = GENERALISATION_ROWS[-1]
REFERENCES = {"oracle": "grammar oracle", "geometric": "geometric rule", "template": "fixed template",
              "majority": "majority consequence", "blind": "blind caption"}
"""The base-rate rows shown beside the models (`bila_model.experiments.base_rates.ROWS`), with their labels."""


@dataclass(frozen=True)
class TableSpec:
    """What `make_table` computes and where (the ``bila-model table`` options)."""

    data: str  # dataset folder
    runs: str  # folder of the runs, NAME-seedS (reused when finished)
    out: str  # folder for table1.md / table1.json, the sweep, the base rates, the diagnosis and the figures
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)  # one run of every kind per seed
    epochs: int = TrainOptions.epochs  # most epochs per run
    jobs: int = 2  # runs trained at once, one thread each
    ray: str | None = None
    """Run the training and test-decoding jobs as Ray tasks: ``"local"`` on a new local instance of
    ``jobs`` CPUs, else on the cluster at this address (``host:port``, ``auto``, ``ray://host:10001``)."""
    generalisation_seeds: int = 1  # the unseen-room, unseen-objects and collision rows on this many first seeds

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"--seeds must be distinct, got {self.seeds}")
        if self.jobs < 1 or self.epochs < 1:
            raise ConfigError("--jobs and --epochs must be positive")
        if not 0 <= self.generalisation_seeds <= len(self.seeds):
            raise ConfigError(f"--generalisation-seeds must be between 0 and the {len(self.seeds)} seeds, "
                              f"got {self.generalisation_seeds}")

    @property
    def generalisation(self) -> bool:
        """Whether the table has the generalisation and collision rows."""
        return self.generalisation_seeds > 0

    def seeds_for(self, item: Kind | Row) -> tuple[int, ...]:
        """The seeds a kind of run is trained on, or a row tested on: all of them for the main table, the
        first `generalisation_seeds` for the generalisation and collision rows."""
        general = item in GENERALISATION_KINDS or item in GENERALISATION_ROWS
        return self.seeds[:self.generalisation_seeds] if general else self.seeds

    def run(self, kind: str, seed: int) -> Path:
        """The run folder of kind ``kind`` (a `KINDS` name) and ``seed``."""
        return Path(self.runs) / f"{kind}-seed{seed}"

    @property
    def kinds(self) -> tuple[Kind, ...]:
        return (*MAIN_KINDS, *GENERALISATION_KINDS) if self.generalisation else MAIN_KINDS

    @property
    def rows(self) -> tuple[Row, ...]:
        return (*MAIN_ROWS, *GENERALISATION_ROWS) if self.generalisation else MAIN_ROWS


def _split_of(kind: Kind) -> str:
    return kind.split if isinstance(kind, CamKind) else kind.pipeline


def check_splits(spec: TableSpec) -> None:
    """Refuse, before any training, a dataset with an empty part in a split the table trains or tests
    on (a small dataset may hold no episode of the held-out room or obstacle types)."""
    splits = DatasetDir(spec.data).splits()
    empty = [f"{s}/{p}" for s in sorted({_split_of(k) for k in spec.kinds}) for p in PARTS if not splits[s][p]]
    if not empty:
        return
    main = {_split_of(k) for k in MAIN_KINDS}
    hint = " or leave out the generalisation rows (--generalisation-seeds 0)" if all(
        e.split("/")[0] not in main for e in empty) else ""
    raise ConfigError(f"{spec.data} has no episodes in {', '.join(empty)}: make a bigger dataset{hint}")


def _options(spec: TableSpec, seed: int) -> TrainOptions:
    return TrainOptions(epochs=spec.epochs, seed=seed)


def _made_with(spec: TableSpec, kind: Kind, seed: int) -> dict:
    """The entries of a run's ``config.json`` that the table decides."""
    common = {"data": str(Path(spec.data).resolve()), "train": asdict(_options(spec, seed))}
    if isinstance(kind, CamKind):
        return {**common, "kind": "cam", "split": kind.split, "cam": CamConfig(mode=kind.mode).to_dict()}
    cam = None if kind.cam is None else str(spec.run(kind.cam, seed).resolve())
    return {**common, "kind": "captioner", "method": kind.method, "pipeline": kind.pipeline, "cam_run": cam,
            "lang": LANG}


def finished(spec: TableSpec, kind: Kind, seed: int) -> dict | None:
    """The summary of a finished run (`bila_model.runs.finished_run`; a CAM once its test metrics are
    written), None while it is to be trained. A finished run made otherwise (another CAM, dataset or
    epochs, e.g. by an older table) is refused rather than reported as this table's."""
    run = spec.run(kind.name, seed)
    summary = finished_run(run, kind.method if isinstance(kind, CaptionerKind) else "cam")  # a CAM has no datastore
    if summary is None or (isinstance(kind, CamKind) and not (run / "metrics.json").exists()):
        return None
    config = json.loads((run / "config.json").read_text(encoding="utf-8"))
    wrong = [k for k, v in _made_with(spec, kind, seed).items() if config.get(k) != v]
    if wrong:
        raise ConfigError(f"{run} was made with other settings ({', '.join(wrong)} in its config.json) than this "
                          "table's: move it away (or pass another --runs) and re-run")
    return summary


# ---- the jobs, in worker processes or Ray tasks -------------------------------------------
def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def _train_job(spec: TableSpec, kind: Kind, seed: int) -> None:
    """Train (or resume) one run; its CAM, if it reads one, is trained already."""
    run = spec.run(kind.name, seed)
    if isinstance(kind, CamKind):
        train_cam(spec.data, run, _options(spec, seed), progress=False, cam_config=CamConfig(mode=kind.mode),
                  split=kind.split)
        return
    cam = None if kind.cam is None else spec.run(kind.cam, seed)
    train_captioner(spec.data, cam, run, _options(spec, seed), kind.method, LANG, progress=False,
                    pipeline=kind.pipeline)


def _test_job(spec: TableSpec, row: Row, seed: int, decode: dict, beam: int) -> tuple[Row, int, dict]:
    metrics = evaluate(spec.run(row.trained, seed), "test", beam=beam, decode=decode, tag=f"table-{row.name}",
                       progress=False)
    return row, seed, metrics


def _interrupt(signum: int, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextmanager
def _pool(spec: TableSpec) -> Iterator[ProcessPoolExecutor | _RayJobs]:
    """``jobs`` one-thread worker processes that stop with the table (or, with ``spec.ray``, `_RayJobs`).
    Ctrl-C reaches the whole process group, but SIGTERM (``kill``, a cluster scheduler's time limit)
    reaches only this process: it is turned into the same interrupt, and the running jobs are
    terminated rather than left to train on as orphans. Their runs resume from the last finished epoch."""
    if spec.ray is not None:
        with _ray_pool(spec) as pool:
            yield pool
        return
    pool = ProcessPoolExecutor(spec.jobs, mp_context=get_context("spawn"), initializer=_one_thread)
    with _sigterm_interrupts():
        try:
            yield pool
        except BaseException:
            # ProcessPoolExecutor (Python < 3.14) cannot terminate running jobs: stop its processes.
            for process in list(pool._processes.values()):
                process.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        else:
            pool.shutdown()


def _slots(pool: ProcessPoolExecutor | _RayJobs, spec: TableSpec) -> int:
    """How many jobs run at once: the local pool's processes, or what the Ray cluster has room for."""
    return pool.slots if isinstance(pool, _RayJobs) else spec.jobs


@contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    in_main = threading.current_thread() is threading.main_thread()  # signal handlers live only there
    previous = signal.signal(signal.SIGTERM, _interrupt) if in_main else None
    try:
        yield
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _ray_job(fn, *args):
    """A table job in a Ray worker: one torch thread, as in the local pool."""
    _one_thread()
    return fn(*args)


class _RayJobs:
    """The table's jobs as Ray tasks, behind `ProcessPoolExecutor.submit`'s interface (a `Future` per job,
    so `train_all` and `test_all` are the same code for both). Each task asks for one GPU when the
    cluster has GPUs, else for one CPU (``slots``: as many jobs as the cluster has of them run at once);
    Ray retries a task whose worker died, and the job resumes its run from the last finished epoch. The
    jobs read the dataset and write the run folders at the same paths on every node: a cluster needs them
    on shared storage (the spec's paths are made absolute first, so a worker's working folder does not
    matter). The sweep, the base rates, the diagnosis and the figures stay in this process, as without
    Ray; every stage caches and resumes as before."""

    def __init__(self, ray, spec: TableSpec) -> None:
        self.ray, self.refs = ray, []
        resources = ray.cluster_resources()
        gpus = resources.get("GPU", 0) >= 1
        self.resources = {"num_gpus": 1} if gpus else {"num_cpus": 1}
        self.slots = max(1, int(resources.get("GPU" if gpus else "CPU", 1)))
        self.task = ray.remote(_ray_job).options(**self.resources, max_retries=2,
                                                 runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
        self.spec = dataclasses.replace(spec, **{k: str(Path(getattr(spec, k)).resolve())
                                                 for k in ("data", "runs", "out")})

    def submit(self, fn, *args) -> Future:
        args = tuple(self.spec if isinstance(a, TableSpec) else a for a in args)
        ref = self.task.remote(fn, *args)
        self.refs.append(ref)
        future: Future = Future()

        def settle(done: Future) -> None:
            try:
                future.set_result(done.result())
            except self.ray.exceptions.RayTaskError as error:  # the job raised: raise that, as the local pool
                future.set_exception(error.cause if isinstance(error.cause, BaseException) else error)
            except BaseException as error:  # noqa: BLE001 - handed on to whoever waits for the job
                future.set_exception(error)

        ref.future().add_done_callback(settle)
        return future

    def cancel(self) -> None:
        for ref in self.refs:
            self.ray.cancel(ref, force=True)


@contextmanager
def _ray_pool(spec: TableSpec) -> Iterator[_RayJobs]:
    """`_RayJobs` on the Ray this process is connected to, else on ``spec.ray`` (a new local instance
    for ``"local"``, shut down on leaving); cancelled (their workers killed) if the table stops early."""
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("--ray needs Ray: pip install -e '.[ray]'") from None
    started = not ray.is_initialized()
    if started:
        local = spec.ray in ("", "local")
        if not local:
            check_ray_address(spec.ray)
        try:
            ray.init(address="local" if local else spec.ray, logging_level="WARNING",
                     **({"num_cpus": spec.jobs, "include_dashboard": False} if local else {}))
        except (ConnectionError, ValueError, RuntimeError) as error:
            raise ConfigError(f"--ray {spec.ray}: cannot connect to a Ray cluster there ({error})") from None
    try:
        pool = _RayJobs(ray, spec)
        with _sigterm_interrupts():
            try:
                yield pool
            except BaseException:
                pool.cancel()
                raise
    finally:
        if started:
            ray.shutdown()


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
        path.write_text(json.dumps(seconds, indent=1) + "\n", encoding="utf-8")


# ---- stage 1: training --------------------------------------------------------------------
def _reads(kind: Kind, seed: int) -> tuple[str, int] | None:
    """The run a job waits for: the same seed's CAM that a captioner reads."""
    return (kind.cam, seed) if isinstance(kind, CaptionerKind) and kind.cam is not None else None


def _train_in_order(pool: ProcessPoolExecutor | _RayJobs, slots: int, spec: TableSpec,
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
    with (_stage_clock(spec, "train"), _pool(spec) as pool,
          tqdm(total=len(todo), desc="train", unit="run") as bar):
        for kind, seed in _train_in_order(pool, _slots(pool, spec), spec, todo):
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
        self.path.write_text(json.dumps(self.rows, indent=1) + "\n", encoding="utf-8")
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
    path.write_text(json.dumps(chosen, indent=1) + "\n", encoding="utf-8")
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
    path.write_text(json.dumps(chosen, indent=1) + "\n", encoding="utf-8")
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
def test_all(spec: TableSpec, chosen: dict) -> dict[tuple[str, int], dict]:
    """Stage 3: every row x seed on its pipeline's test split with the chosen options (cached per run);
    keyed by (row name, seed)."""
    results, todo = {}, []
    for seed in spec.seeds:
        for row in [r for r in spec.rows if seed in spec.seeds_for(r)]:
            path = spec.run(row.trained, seed) / f"metrics-test-table-{row.name}.json"
            decode, beam = _decode_for(row.method, chosen["knn"]), _beam_for(row, chosen)
            if path.exists():
                cached = json.loads(path.read_text(encoding="utf-8"))
                if cached["beam"] == beam and all(cached[k] == v for k, v in decode.items()):
                    results[row.name, seed] = cached
                    continue
            todo.append((row, seed, decode, beam))
    if todo:
        with (_stage_clock(spec, "test"), _pool(spec) as pool,
              tqdm(total=len(todo), desc="test", unit="run") as bar):
            for future in as_completed([pool.submit(_test_job, spec, *job) for job in todo]):
                row, seed, _ = future.result()
                bar.update()
                path = spec.run(row.trained, seed) / f"metrics-test-table-{row.name}.json"
                results[row.name, seed] = json.loads(path.read_text(encoding="utf-8"))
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

    from bila_model.data import PAD
    from bila_model.models.knn import knn_distribution, mix_log_probs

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
    path.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return result


# ---- statistics ---------------------------------------------------------------------------
def paired_bootstrap(a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = BOOTSTRAP
                     ) -> tuple[float, float, float, float]:
    """Mean of a - b, its 95% bootstrap interval, and the one-sided p-value P(mean(a - b) <= 0)."""
    diff = a - b
    means = diff[rng.integers(0, len(diff), (n, len(diff)))].mean(1)
    low, high = np.quantile(means, [0.025, 0.975])
    return float(diff.mean()), float(low), float(high), float((means <= 0).mean())


def wilcoxon(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p-value of the Wilcoxon signed-rank test of a vs b (zero differences dropped)."""
    from scipy.stats import wilcoxon as scipy_wilcoxon

    diff = a - b
    if not np.any(diff):
        return 1.0
    return float(scipy_wilcoxon(a, b, zero_method="wilcox").pvalue)


def seed_ttest(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p-value of the paired t-test of a vs b over seeds (one score per seed each): whether the
    difference stands out against how much the seeds vary. NaN with fewer than two seeds, or when every
    seed's difference is zero (nothing to test)."""
    from scipy.stats import ttest_rel

    if len(a) < 2 or not np.any(a - b):
        return math.nan
    return float(ttest_rel(a, b).pvalue)


# ---- stage 5: the table -------------------------------------------------------------------
def _mean_std(runs: list[dict]) -> dict:
    """Mean, standard deviation and the seeds' own scores (in seed order: the spread is read from them) of
    every metric the runs have (a metric without items, e.g. the order with no comparable pair, is left out)."""
    stats = {}
    for k in METRICS:
        if all(r[k] is not None for r in runs):
            scores = [float(r[k]) for r in runs]
            stats[k] = {"mean": float(np.mean(scores)),
                        "std": float(np.std(scores, ddof=1)) if len(scores) > 1 else 0.0, "seeds": scores}
    return stats


def _compare(spec: TableSpec, results: dict[tuple[str, int], dict], row: Row, metric: str) -> dict:
    """The full model against ``row`` on ``metric``: paired over the test episodes (each episode's score
    averaged over seeds; the difference in points), and over the seeds' scores."""
    episodes = sorted(results[FULL.name, spec.seeds[0]]["per_item"][metric], key=int)

    def per_episode(name: str) -> np.ndarray:
        return np.mean([[results[name, s]["per_item"][metric][e] for e in episodes] for s in spec.seeds], 0)

    full, other = per_episode(FULL.name), per_episode(row.name)
    mean, low, high, p_boot = paired_bootstrap(full, other, np.random.default_rng(0))
    by_seed = [np.array([results[name, s][metric] for s in spec.seeds]) for name in (FULL.name, row.name)]
    p_seeds = seed_ttest(*by_seed)
    return {"mean_difference": 100 * mean, "ci95": [100 * low, 100 * high], "p_bootstrap": p_boot,
            "p_wilcoxon": wilcoxon(full, other), "p_seeds": None if math.isnan(p_seeds) else p_seeds}


def aggregate(spec: TableSpec, results: dict[tuple[str, int], dict]) -> dict:
    """Mean +- std over seeds of every row, and the tests of the full model against each other main row
    (`TESTED` metrics). ``results``: `test_all`'s."""

    def over_seeds(row: Row) -> dict:
        return _mean_std([results[row.name, s] for s in spec.seeds_for(row)])

    first = spec.seeds[0]
    return {"episodes": results[FULL.name, first]["episodes"],
            "methods": {row.name: over_seeds(row) for row in MAIN_ROWS},
            "tests": {row.name: {m: _compare(spec, results, row, m) for m in TESTED} for row in MAIN_ROWS[1:]},
            "generalisation": {row.name: {"split": f"{row.pipeline}/test", "metrics": over_seeds(row),
                                          "episodes": results[row.name, first]["episodes"]}
                               for row in spec.rows if row in GENERALISATION_ROWS}}


def _commit(out: Path, code: Path = Path(__file__).parent) -> str:
    """The commit of the repository holding ``code``, ``-dirty`` when a tracked file outside the table's own
    output folder differs from it (the sweep and diagnosis caches in ``out`` change while the table runs;
    they are results, not code); ``unknown`` outside a git checkout."""
    try:
        done = subprocess.run(["git", "rev-parse", "--show-toplevel", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=code, check=True)
        root, head = done.stdout.splitlines()
        out = out.resolve()
        excluded = [f":(exclude){out.relative_to(root)}"] if out.is_relative_to(root) else []
        changed = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", ".", *excluded], cwd=root).returncode
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if changed else "")


def _command(spec: TableSpec) -> str:
    """The command that makes (and, re-run, resumes) this table; ``make table`` runs it on the default preset."""
    return (f"bila-model table --data {spec.data} --runs {spec.runs} --out {spec.out} "
            f"--seeds {' '.join(map(str, spec.seeds))} --epochs {spec.epochs}"
            f" --generalisation-seeds {spec.generalisation_seeds}")


COLUMN_NAMES = {"grounded_obstacle_f1": "obstacle F1", "grounded_consequence_f1": "consequence F1",
                "grounded_order": "order", "grounded_collision": "collision acc."}


def _spread(stats: dict, col: str, seeds: int) -> str:
    """A cell of a row over seeds: mean +- std (the mean alone for one seed)."""
    if col not in stats:
        return "n/a"
    return f"{stats[col]['mean']:.2f}" + (f" +- {stats[col]['std']:.2f}" if seeds > 1 else "")


def _value(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def _header(first: list[str], cols: list[str]) -> list[str]:
    return ["| " + " | ".join([*first, *(COLUMN_NAMES.get(c, c) for c in cols)]) + " |",
            "|---" * (len(first) + len(cols)) + "|"]


def _reference_lines(refs: dict, cols: list[str]) -> list[str]:
    """The base-rate rows of a table: one value each (no training, so no seeds)."""
    return [f"| reference: {label} | " + " | ".join(_value(refs["rows"][ref][c]) for c in cols) + " |"
            for ref, label in REFERENCES.items()]


def _tests_lines(summary: dict) -> list[str]:
    lines = ["| full model vs | metric | difference [95% CI] | p (bootstrap) | p (Wilcoxon) | p (seeds, paired t) |",
             "|---" * 6 + "|"]
    for row in MAIN_ROWS[1:]:
        for metric in TESTED:
            test = summary["tests"][row.name][metric]
            p_seeds = "n/a" if test["p_seeds"] is None else f"{test['p_seeds']:.2g}"
            lines.append(f"| {row.label} | {COLUMN_NAMES.get(metric, metric)} | {test['mean_difference']:+.2f} "
                         f"[{test['ci95'][0]:+.2f}, {test['ci95'][1]:+.2f}] | {test['p_bootstrap']:.4f} | "
                         f"{test['p_wilcoxon']:.2g} | {p_seeds} |")
    return lines


def _generalisation_lines(spec: TableSpec, summary: dict, cols: list[str]) -> list[str]:
    """The full model on caption/test beside its runs on the held-out room and obstacle types, then the
    collision rows: its caption_mixed runs beside the base rates there."""
    seeds, general, rows = len(spec.seeds), spec.generalisation_seeds, summary["generalisation"]
    lines = ["", "## Generalisation", "",
             "The full model trained and tested on each pipeline (its CAM trained on the pipeline's CAM split: no "
             "test image was a CAM training image), decoded with the full model's choice; "
             + (f"its first {general} seeds." if general > 1 else "its first seed only."), "",
             *_header(["row", "test split", "episodes"], cols),
             f"| {FULL.label} | {FULL.pipeline}/test | {summary['episodes']} | "
             + " | ".join(_spread(summary["methods"][FULL.name], c, seeds) for c in cols) + " |"]
    for row in GENERALISATION_ROWS[:-1]:
        entry = rows[row.name]
        lines.append(f"| {row.label} | {entry['split']} | {entry['episodes']} | "
                     + " | ".join(_spread(entry["metrics"], c, general) for c in cols) + " |")
    entry, refs = rows[COLLISION_ROW.name], summary["references"][rows[COLLISION_ROW.name]["split"]]
    lines += ["", f"## Saying whether anything is hit ({entry['split']}, {entry['episodes']} episodes, safe ones too)",
              "", f"The full model trained on {COLLISION_ROW.pipeline} (its seed's supervised CAM) beside the base "
              "rates on the same split; collision acc.: a contact is stated exactly when the episode collides.", "",
              *_header(["row"], cols),
              f"| {COLLISION_ROW.label} | " + " | ".join(_spread(entry["metrics"], c, general) for c in cols) + " |",
              *_reference_lines(refs, cols)]
    return lines


def _diagnosis_lines(diagnosis: dict, knn: dict) -> list[str]:
    return ["", "## What the datastore adds", "",
            f"Teacher-forced on {diagnosis['tokens']} next tokens of validation episodes (`diagnosis.json`): "
            f"accuracy {100 * diagnosis['acc_model']:.1f} % for the model alone, "
            f"{100 * diagnosis['acc_knn']:.1f} % for p_knn alone, {100 * diagnosis['acc_mix']:.1f} % mixed; "
            f"NLL {diagnosis['nll_model']:.3f} -> {diagnosis['nll_mix']:.3f} nats; the gold token is among "
            f"the {knn['k']} neighbours' tokens {100 * diagnosis['gold_in_knn']:.1f} % of the time."]


def _hours(hours: dict) -> str:
    return ", ".join(f"{name} {h:.2f} h" for name, h in hours.items())


def write_table(spec: TableSpec, summary: dict, chosen: dict, timing: dict) -> Path:
    """``table1.json`` and ``table1.md``: the main table (method rows and reference rows), the tests, the
    generalisation and collision rows, the datastore's diagnosis, the chosen decoding, how it was made."""
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"commit": _commit(out), "seeds": list(spec.seeds), "generalisation_seeds": spec.generalisation_seeds,
            "epochs": spec.epochs, "data": spec.data,
            "command": _command(spec), "decode": chosen["knn"], "beam": chosen["beam"],
            "selected_on": chosen["selected_on"], "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            **timing}
    (out / "table1.json").write_text(json.dumps({**summary, "meta": meta}, indent=1) + "\n", encoding="utf-8")
    seeds = len(spec.seeds)
    cols = [k for k in METRICS if k in summary["methods"][FULL.name]]
    main_split = f"{FULL.pipeline}/test"
    lines = [f"# Table 1 on our data ({summary['episodes']} {main_split} episodes, {seeds} seed"
             + "s" * (seeds > 1) + ")", "",
             ("Mean +- standard deviation over seeds" if seeds > 1 else "One seed")
             + " (each seed trains its own CAM); n-gram metrics x100 (pycocoevalcap), grounded scores in % "
             "(from the event record; `bila_model.metrics.grounded_scores`). Reference rows: captions that learn "
             "nothing (`bila_model.experiments.base_rates`), scored by the same code on the same episodes.", "",
             *_header(["row"], cols)]
    lines += [f"| {row.label} | " + " | ".join(_spread(summary["methods"][row.name], c, seeds) for c in cols) + " |"
              for row in MAIN_ROWS]
    lines += _reference_lines(summary["references"][main_split], cols)
    lines += ["", "## The full model against each row", "",
              f"Paired over the {summary['episodes']} test episodes (each episode's score averaged over seeds; the "
              "difference in points with its 95% bootstrap interval, the one-sided bootstrap p and the two-sided "
              "Wilcoxon signed-rank p) and over the seeds' scores (two-sided paired t-test; n/a with one seed).", "",
              *_tests_lines(summary)]
    if spec.generalisation:
        lines += _generalisation_lines(spec, summary, cols)
    knn, grid = chosen["knn"], chosen["grid"]
    if summary.get("diagnosis"):
        lines += _diagnosis_lines(summary["diagnosis"], knn)
    lines += ["", "## Decoding chosen on validation", "",
              f"On {chosen['selected_on']} (`sweep.json`), from lambda {grid['lam']} x temperature "
              f"{grid['temperature']} x beam {grid['beam']}, then k {grid['k']}: lambda {knn['lam']}, temperature "
              f"{knn['temperature']}, k {knn['k']}; beam per row: "
              + ", ".join(f"{row.label} {chosen['beam'][row.name]}" for row in MAIN_ROWS)
              + (" (the generalisation rows: the full model's)." if spec.generalisation else "."),
              "", "## How it was made", "",
              f"- Command: `{meta['command']}` (resumable: re-run it after an interruption).",
              f"- Commit: `{meta['commit']}`; dataset `{Path(spec.data).name}`; seeds {list(spec.seeds)}; "
              f"up to {spec.epochs} epochs with early stopping on validation loss.",
              f"- Machine: {meta['machine']}; run time of the jobs (one thread each, {spec.jobs} at a time), "
              f"training per kind of run: {_hours(timing['train_hours'])}; test decoding "
              f"{timing['test_hours']:.2f} h. Wall time per stage: {_hours(timing['stage_hours'])}.", ""]
    (out / "table1.md").write_text("\n".join(lines), encoding="utf-8")
    return out / "table1.md"


def write_figures(spec: TableSpec, n_best: int = 3, n_worst: int = 3) -> None:
    """``error_analysis.md`` of the full model's 50 lowest-CIDEr-D test episodes (first seed), and
    qualitative figures of the first seed's runs of the paper's methods in ``figures/`` (with its CAM's map)."""
    from bila_model.experiments.analysis import run_error_analysis, write_error_analysis
    from bila_model.experiments.figures import figures_for_runs

    seed = spec.seeds[0]
    full = spec.run(FULL.trained, seed)
    n = min(50, len(json.loads((full / f"predictions-test-table-{FULL.name}.json").read_text(encoding="utf-8"))))
    write_error_analysis(run_error_analysis(full, f"test-table-{FULL.name}", n, spec.data), spec.out)
    figures = Path(spec.out) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for old in figures.glob("episode-*.png"):  # the episodes shown change with the runs
        old.unlink()
    figures_for_runs(spec.data, spec.run("cam", seed), {row.label: spec.run(row.trained, seed) for row in METHOD_ROWS},
                     FULL.label, figures, {row.label: f"test-table-{row.name}" for row in METHOD_ROWS}, n_best, n_worst)


def _timing(spec: TableSpec, results: dict[tuple[str, int], dict]) -> dict:
    """The jobs' run times, summed from the runs' records (so a re-run over cached runs reports the same),
    and each stage's wall time (`_stage_clock`)."""
    path = Path(spec.out) / "stage-seconds.json"
    stages = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    return {"train_hours": {k.name: sum(finished(spec, k, s)["train_seconds"] for s in spec.seeds_for(k)) / 3600
                            for k in spec.kinds},
            "test_hours": sum(r["decode_seconds"] for r in results.values()) / 3600,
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
