"""The paper's Table 1 on our data: five methods x several seeds, chosen on val, tested on test.

Stages, each cached in its run folders so that an interrupted table continues
where it stopped (re-run the same command):

1. Train: every trained method x seed, ``jobs`` at a time, one thread each
   (on a small CPU two one-thread jobs train ~1.5x faster than one two-thread
   job); or, with ``ray``, as Ray tasks across a cluster (`_RayJobs`).
   ``nnfcm-no-nncm`` trains exactly what ``nnfcm`` trains (only its decoding
   differs), so it is NNFCM's weights decoded with lambda = 0: the ablation
   isolates the NNCM.
2. Sweep on the validation split only: the NNCM's lambda x temperature x beam,
   then k, on the first seed's NNFCM (``sweep-knn.json``, which needs only that
   run), then greedy vs beam 3 for every method on its first-seed run (``sweep.json``).
3. Test: every method x seed decoded with the chosen options
   (``metrics-test-table.json`` in each run).
4. Aggregate: mean +- std over seeds of the corpus metrics, and paired tests of
   the full model against each other method over the per-episode CIDEr-D
   (averaged over seeds): a paired bootstrap and the Wilcoxon signed-rank test.
   Writes ``table1.md`` and ``table1.json``, with `knn_diagnosis` (what the
   datastore adds to the model, teacher-forced on validation).
5. ``error_analysis.md`` and ``figures/`` of the first seed's runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import signal
import subprocess
import threading
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_model.data import batches, captioner_batch
from bila_model.evaluate import evaluate, load_split, score_split
from bila_model.metrics import HEADLINE_METRICS
from bila_model.models import KNN_METHODS, METHODS, encode_batch
from bila_model.models.decode import DecodeOptions
from bila_model.runs import finished_run, load_captioner
from bila_model.train import TrainOptions, train_captioner
from bila_sim import ConfigError, MissingDependencyError
from bila_sim.data import check_ray_address

LABELS = {"nnfcm": "NNFCM (full)", "nnfcm-no-nncm": "NNFCM w/o NNCM", "nnfcm-no-cam": "NNFCM w/o CAM",
          "rfcm": "RFCM", "sat": "SAT"}
TRAINED_AS = {"nnfcm-no-nncm": "nnfcm"}
"""Methods whose runs are another method's weights (decoded differently)."""
METRICS = HEADLINE_METRICS
SWEEP_LAMBDA = (0.1, 0.25, 0.5, 0.75)
SWEEP_TEMPERATURE = (1.0, 10.0, 100.0, 1000.0)
SWEEP_K = (16, 64, 128, 256)
SWEEP_BEAM = (1, 3)
SWEEP_EPISODES = 200
"""The sweep decodes the first 200 validation episodes: its ~45 decodings, most with exact kNN
search, would take longer than training all of a seed's runs over the whole split on 2 cores."""
BOOTSTRAP = 10_000


@dataclass(frozen=True)
class TableSpec:
    """What `make_table` computes and where (the ``bila-model table`` options)."""

    data: str  # dataset folder
    cam: str  # the trained CAM run every captioner reads
    runs: str  # folder of the captioner runs, METHOD-seedS (reused when finished)
    out: str  # folder for table1.md / table1.json, the sweep, the diagnosis and the figures
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)  # one run per method and seed
    epochs: int = TrainOptions.epochs  # most epochs per run
    jobs: int = 2  # runs trained at once, one thread each
    ray: str | None = None
    """Run the training and test-decoding jobs as Ray tasks: ``"local"`` on a new local instance of
    ``jobs`` CPUs, else on the cluster at this address (``host:port``, ``auto``, ``ray://host:10001``)."""

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"--seeds must be distinct, got {self.seeds}")
        if self.jobs < 1 or self.epochs < 1:
            raise ConfigError("--jobs and --epochs must be positive")

    def run(self, method: str, seed: int) -> Path:
        return Path(self.runs) / f"{TRAINED_AS.get(method, method)}-seed{seed}"


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def _train_job(spec: TableSpec, method: str, seed: int) -> tuple[str, int, dict]:
    result = train_captioner(spec.data, spec.cam, spec.run(method, seed),
                                      TrainOptions(epochs=spec.epochs, seed=seed), method, progress=False)
    return method, seed, result


def _test_job(spec: TableSpec, method: str, seed: int, decode: dict, beam: int) -> tuple[str, int, dict]:
    metrics = evaluate(spec.run(method, seed), "test", beam=beam, decode=decode,
                                tag=f"table-{method}", progress=False)
    return method, seed, metrics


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
    cluster has GPUs, else for one CPU; Ray retries a task whose worker died, and the job resumes its run
    from the last finished epoch. The jobs read the dataset and CAM and write the run folders at the
    same paths on every node: a cluster needs them on shared storage (the spec's paths are made
    absolute first, so a worker's working folder does not matter). The sweep, the diagnosis and the
    figures stay in this process, as without Ray; every stage caches and resumes as before."""

    def __init__(self, ray, spec: TableSpec) -> None:
        self.ray, self.refs = ray, []
        gpus = ray.cluster_resources().get("GPU", 0) >= 1
        self.resources = {"num_gpus": 1} if gpus else {"num_cpus": 1}
        self.task = ray.remote(_ray_job).options(**self.resources, max_retries=2,
                                                 runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
        self.spec = dataclasses.replace(spec, **{k: str(Path(getattr(spec, k)).resolve())
                                                 for k in ("data", "cam", "runs", "out")})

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


def train_all(spec: TableSpec) -> None:
    """Stage 1: every trained run, skipping the finished ones."""
    todo = [(m, s) for s in spec.seeds for m in METHODS if m not in TRAINED_AS
            and finished_run(spec.run(m, s), m) is None]
    if not todo:
        return
    with _pool(spec) as pool, tqdm(total=len(todo), desc="train", unit="run") as bar:
        futures = [pool.submit(_train_job, spec, m, s) for m, s in todo]
        for future in as_completed(futures):
            method, seed, result = future.result()
            bar.update()
            tqdm.write(f"{method} seed {seed}: best epoch {result['best_epoch']} of {result['epochs']}, "
                       f"{result['train_seconds'] / 60:.1f} min ({result['stopped']})")


class _ValScorer:
    """Decodes the validation episodes (loaded once; the same inputs for every method) with any run
    and options, and keeps every row scored, keyed by method, options and the run's weights (a
    retrained run is scored again)."""

    def __init__(self, spec: TableSpec, scorer) -> None:
        self.spec, self.scorer = spec, scorer
        self.path = Path(spec.out) / "sweep-rows.json"  # every decoding scored so far: a sweep resumes
        self.rows = json.loads(self.path.read_text(encoding="utf-8")) if self.path.exists() else []
        self.weights: dict[str, str] = {}  # method -> `weights_id` of its first-seed run
        # method -> its first-seed run (model, vocab, config, datastore); NNFCM's vocabulary and config load the split
        self.loaded: dict[str, tuple] = {"nnfcm": load_captioner(spec.run("nnfcm", spec.seeds[0]))}
        _, vocab, config, _ = self.loaded["nnfcm"]
        self.split = load_split(config, vocab, "val", limit=SWEEP_EPISODES, progress=False)

    def __call__(self, method: str, options: DecodeOptions) -> float:
        if method not in self.weights:
            self.weights[method] = weights_id(self.spec.run(method, self.spec.seeds[0]))
        for row in self.rows:
            if (row["method"] == method and row.get("weights") == self.weights[method]
                    and all(row[k] == v for k, v in asdict(options).items())):
                return row["CIDEr-D"]
        if method not in self.loaded:
            self.loaded[method] = load_captioner(self.spec.run(method, self.spec.seeds[0]))
        model, vocab, config, store = self.loaded[method]
        metrics, _, _ = score_split(model, vocab, store, self.split, options, config["lang"], self.scorer)
        self.rows.append({"method": method, "weights": self.weights[method], **asdict(options),
                          **{k: metrics[k] for k in METRICS}})
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps(self.rows, indent=1) + "\n", encoding="utf-8")
        tqdm.write(f"val {method} {options}: CIDEr-D {metrics['CIDEr-D']:.2f}")
        return metrics["CIDEr-D"]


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
    cached = _cached(path, grid=grid, weights=weights_id(spec.run("nnfcm", spec.seeds[0])))
    if cached is not None:
        return cached
    with CaptionScorer() as scorer:
        score = _ValScorer(spec, scorer)
        options = [DecodeOptions(lam=lam, temperature=t, beam=b)
                   for b in SWEEP_BEAM for lam in SWEEP_LAMBDA for t in SWEEP_TEMPERATURE]
        best = max(tqdm(options, desc="sweep lambda x T x beam"), key=lambda o: score("nnfcm", o))
        by_k = {k: score("nnfcm", dataclasses.replace(best, k=k)) for k in SWEEP_K}
        best = dataclasses.replace(best, k=max(by_k, key=lambda k: (by_k[k], k == best.k)))
    chosen = {"knn": {"lam": best.lam, "temperature": best.temperature, "k": best.k}, "beam": best.beam,
              "grid": grid, "weights": score.weights["nnfcm"], "rows": score.rows,
              "selected_on": f"first {SWEEP_EPISODES} val episodes, {spec.run('nnfcm', spec.seeds[0]).name}, CIDEr-D"}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(chosen, indent=1) + "\n", encoding="utf-8")
    return chosen


def sweep(spec: TableSpec) -> dict:
    """Stage 2: `sweep_knn`, then greedy vs beam 3 for each method on its first-seed run (validation
    split, CIDEr-D); cached in ``sweep.json``."""
    from bila_model.metrics import CaptionScorer

    path = Path(spec.out) / "sweep.json"
    knn = sweep_knn(spec)
    weights = {m: weights_id(spec.run(m, spec.seeds[0])) for m in METHODS}
    cached = _cached(path, knn=knn["knn"], grid=knn["grid"], beams=list(SWEEP_BEAM), weights=weights)
    if cached is not None:
        return cached
    beams = {}
    with CaptionScorer() as scorer:
        score = _ValScorer(spec, scorer)
        for method in METHODS:
            by_beam = {b: score(method, DecodeOptions(**_decode_for(method, knn["knn"]), beam=b)) for b in SWEEP_BEAM}
            beams[method] = max(by_beam, key=lambda b: (by_beam[b], -b))
    chosen = {"knn": knn["knn"], "grid": knn["grid"], "beams": list(SWEEP_BEAM), "beam": beams, "weights": weights,
              "rows": score.rows,
              "selected_on": f"first {SWEEP_EPISODES} val episodes, seed {spec.seeds[0]}, CIDEr-D"}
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


def test_all(spec: TableSpec, chosen: dict) -> dict[tuple[str, int], dict]:
    """Stage 3: every method x seed on test with the chosen options (cached per run)."""
    results, todo = {}, []
    for seed in spec.seeds:
        for method in METHODS:
            path = spec.run(method, seed) / f"metrics-test-table-{method}.json"
            decode, beam = _decode_for(method, chosen["knn"]), chosen["beam"][method]
            if path.exists():
                cached = json.loads(path.read_text(encoding="utf-8"))
                if cached["beam"] == beam and all(cached[k] == v for k, v in decode.items()):
                    results[method, seed] = cached
                    continue
            todo.append((method, seed, decode, beam))
    if todo:
        with _pool(spec) as pool, tqdm(total=len(todo), desc="test", unit="run") as bar:
            for future in as_completed([pool.submit(_test_job, spec, *job) for job in todo]):
                method, seed, _ = future.result()
                bar.update()
                path = spec.run(method, seed) / f"metrics-test-table-{method}.json"
                results[method, seed] = json.loads(path.read_text(encoding="utf-8"))
    return results


def knn_diagnosis(spec: TableSpec, knn: dict) -> dict:
    """What the datastore knows: teacher-forced next-token accuracy and NLL on the sweep's validation
    episodes (first reference) of the model alone, of p_knn alone and of the chosen mix, and how often
    the gold token is among the neighbours' values. Cached in ``diagnosis.json``."""
    import torch
    from torch.nn import functional as F

    from bila_model.data import PAD
    from bila_model.models.knn import knn_distribution, mix_log_probs

    path = Path(spec.out) / "diagnosis.json"
    weights = weights_id(spec.run("nnfcm", spec.seeds[0]))
    cached = _cached(path, knn=knn, weights=weights)
    if cached is not None:
        return cached
    model, vocab, config, store = load_captioner(spec.run("nnfcm", spec.seeds[0]))
    split = load_split(config, vocab, "val", limit=SWEEP_EPISODES, progress=False)
    sums = dict.fromkeys(("tokens", "acc_model", "acc_knn", "acc_mix", "nll_model", "nll_mix", "gold_in_knn"), 0.0)
    with torch.no_grad():
        for rows in batches(len(split.data.index), 32, None):
            batch = captioner_batch(split.data, rows)
            logits, z = model.decode(encode_batch(model, batch), batch["tokens"][:, :-1])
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
    result = {"tokens": int(n), **{k: v / n for k, v in sums.items()}, "knn": knn, "weights": weights}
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


# ---- the table ----------------------------------------------------------------------------
def aggregate(spec: TableSpec, results: dict[tuple[str, int], dict]) -> dict:
    """Mean +- std over seeds per method, and the paired tests of NNFCM against each other method."""
    table = {}
    for method in METHODS:
        runs = [results[method, s] for s in spec.seeds]
        table[method] = {k: {"mean": float(np.mean([r[k] for r in runs])),
                             "std": float(np.std([r[k] for r in runs], ddof=1)) if len(runs) > 1 else 0.0}
                         for k in METRICS if runs[0][k] is not None}
    episodes = sorted(results["nnfcm", spec.seeds[0]]["per_item"]["CIDEr-D"], key=int)

    def per_episode(method: str) -> np.ndarray:
        return np.mean([[results[method, s]["per_item"]["CIDEr-D"][e] for e in episodes] for s in spec.seeds], 0)

    full = per_episode("nnfcm")
    tests = {}
    for method in METHODS[1:]:
        other = per_episode(method)
        mean, low, high, p_boot = paired_bootstrap(full, other, np.random.default_rng(0))
        tests[method] = {"mean_difference": 100 * mean, "ci95": [100 * low, 100 * high],
                         "p_bootstrap": p_boot, "p_wilcoxon": wilcoxon(full, other)}
    return {"methods": table, "tests": tests, "episodes": len(episodes)}


def _commit() -> str:
    try:
        done = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, check=True)
        return done.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_table(spec: TableSpec, summary: dict, chosen: dict, timing: dict) -> Path:
    """``table1.json`` and ``table1.md``: the numbers first, then how they were made."""
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"commit": _commit(), "seeds": list(spec.seeds), "epochs": spec.epochs, "data": spec.data,
            "command": f"make table SEEDS=\"{' '.join(map(str, spec.seeds))}\"", "decode": chosen["knn"],
            "beam": chosen["beam"], "machine": f"{platform.machine()}, {os.cpu_count()} cores", **timing}
    (out / "table1.json").write_text(json.dumps({**summary, "meta": meta}, indent=1) + "\n", encoding="utf-8")
    cols = [k for k in METRICS if k in summary["methods"]["nnfcm"]]
    names = {"grounded_obstacle_f1": "obstacle F1", "grounded_consequence_f1": "consequence F1",
             "grounded_order": "order", "grounded_collision": "collision acc."}
    seeds = f"{len(spec.seeds)} seed" + "s" * (len(spec.seeds) > 1)
    lines = [f"# Table 1 on our data ({summary['episodes']} test episodes, {seeds})", "",
             ("Mean +- standard deviation over seeds" if len(spec.seeds) > 1 else "One seed")
             + "; n-gram metrics x100 (pycocoevalcap), grounded "
             "scores in % (from the event record; `bila_model.metrics.grounded_scores`). p: the full model "
             "against the row's method, paired "
             "over test episodes on CIDEr-D (averaged over seeds); one-sided bootstrap and two-sided Wilcoxon.", "",
             "| method | " + " | ".join(names.get(c, c) for c in cols) + " | dCIDEr-D [95% CI] | p (bootstrap) "
             "| p (Wilcoxon) |", "|---" * (len(cols) + 4) + "|"]
    for method in METHODS:
        row = summary["methods"][method]
        cells = [f"{row[c]['mean']:.2f}" + (f" +- {row[c]['std']:.2f}" if len(spec.seeds) > 1 else "") for c in cols]
        test = summary["tests"].get(method)
        extra = (["", "", ""] if test is None else
                 [f"{test['mean_difference']:+.2f} [{test['ci95'][0]:+.2f}, {test['ci95'][1]:+.2f}]",
                  f"{test['p_bootstrap']:.4f}", f"{test['p_wilcoxon']:.2g}"])
        lines.append(f"| {LABELS[method]} | " + " | ".join(cells + extra) + " |")
    knn, grid = chosen["knn"], chosen["grid"]
    diagnosis = summary.get("diagnosis")
    if diagnosis:
        lines += ["", "## What the datastore adds", "",
                  f"Teacher-forced on {diagnosis['tokens']} next tokens of validation episodes (`diagnosis.json`): "
                  f"accuracy {100 * diagnosis['acc_model']:.1f} % for the model alone, "
                  f"{100 * diagnosis['acc_knn']:.1f} % for p_knn alone, {100 * diagnosis['acc_mix']:.1f} % mixed; "
                  f"NLL {diagnosis['nll_model']:.3f} -> {diagnosis['nll_mix']:.3f} nats; the gold token is among "
                  f"the {knn['k']} neighbours' tokens {100 * diagnosis['gold_in_knn']:.1f} % of the time."]
    lines += ["", "## How it was made", "",
              f"- Command: `{meta['command']}` (resumable: re-run it after an interruption).",
              f"- Commit: `{meta['commit']}`; dataset `{Path(spec.data).name}`; seeds {list(spec.seeds)}; "
              f"up to {spec.epochs} epochs with early stopping on validation loss.",
              f"- Chosen on the validation split (seed {spec.seeds[0]}, CIDEr-D; `sweep.json`) from lambda "
              f"{grid['lam']} x temperature {grid['temperature']} x beam {grid['beam']}, then k {grid['k']}: "
              f"lambda {knn['lam']}, temperature {knn['temperature']}, k {knn['k']}; beam per method: "
              + ", ".join(f"{LABELS[m]} {b}" for m, b in chosen["beam"].items()) + ".",
              f"- Machine: {meta['machine']}; run time of the jobs (one thread each, {spec.jobs} at a time): "
              f"training {timing['train_hours']:.1f} h, test decoding {timing['test_hours']:.1f} h.",
              ""]
    (out / "table1.md").write_text("\n".join(lines), encoding="utf-8")
    return out / "table1.md"


def write_figures(spec: TableSpec, n_best: int = 3, n_worst: int = 3) -> None:
    """``error_analysis.md`` of the full model's 50 lowest-CIDEr-D test episodes (first seed), and
    qualitative figures of the first seed's runs in ``figures/``."""
    from bila_model.experiments.analysis import run_error_analysis, write_error_analysis
    from bila_model.experiments.figures import figures_for_runs

    seed = spec.seeds[0]
    full = spec.run("nnfcm", seed)
    n = min(50, len(json.loads((full / "predictions-test-table-nnfcm.json").read_text(encoding="utf-8"))))
    write_error_analysis(run_error_analysis(full, "test-table-nnfcm", n, spec.data), spec.out)
    figures = Path(spec.out) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for old in figures.glob("episode-*.png"):  # the episodes shown change with the runs
        old.unlink()
    figures_for_runs(spec.data, spec.cam, {LABELS[m]: spec.run(m, seed) for m in METHODS}, LABELS["nnfcm"],
                     figures, {LABELS[m]: f"test-table-{m}" for m in METHODS}, n_best, n_worst)


def make_table(spec: TableSpec) -> Path:
    """All stages; each skips what is already done. The run times it reports are summed from the runs'
    records, so a re-run over cached runs writes the same table."""
    train_all(spec)
    chosen = sweep(spec)
    results = test_all(spec, chosen)
    summary = aggregate(spec, results)
    summary["diagnosis"] = knn_diagnosis(spec, chosen["knn"])
    write_figures(spec)
    train_seconds = sum(finished_run(spec.run(m, s), m)["train_seconds"]
                        for s in spec.seeds for m in METHODS if m not in TRAINED_AS)
    timing = {"train_hours": train_seconds / 3600,
              "test_hours": sum(r["decode_seconds"] for r in results.values()) / 3600}
    return write_table(spec, summary, chosen, timing)
