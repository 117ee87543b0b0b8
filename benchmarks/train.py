"""Training speed: milliseconds per training step of every method and of the CAM, and the stages of a
captioner run around its epochs, against an earlier revision's code; then samples per second of the CAM
and NNFCM through the command line, 1 process against 2 gloo processes on the CPU, and on CUDA where
there is a GPU.

Run: ``.venv/bin/python benchmarks/train.py [--data DIR | --episodes 192] [--sections steps stages throughput]
[--baseline DIR] [--threads N] [--steps 20] [--epochs 3] [--repeats 3] [--configs cpu gloo2 cuda]
[--models cam nnfcm]``

``steps`` and ``stages`` time this tree's code and, with ``--baseline DIR`` (a worktree of an earlier
revision: ``git worktree add /tmp/base HEAD``), that tree's, each in its own process (``PYTHONPATH``)
with ``--threads`` torch threads, in turns (repetition 1 of both trees, then repetition 2 in the other
order, ...), on the same dataset and CAM:

* ``steps``: a training step at batch 16 (the batch built as ``fit`` builds it: a random reference
  per episode, ``captioner_batch`` / ``image_batch``; forward, backward, Adam) of each captioner
  method on the frozen CAM's features of the ``caption`` training split, and of the CAM on the
  ``cam`` split; the median over ``--steps`` steps after 3 of warm-up, then the median over repetitions;
* ``stages``: what a captioner run does besides its epochs: the arrays of the caption split once the
  CAM's run has cached every episode (from a cache that only the CAM's run wrote), the frozen CAM's
  features of the training and validation episodes, one validation pass, and the NNCM datastore.

``throughput``: every configuration trains through the command line, as a user would (``bila-model train``, under
``torchrun --standalone --nproc_per_node N`` for the gloo rows), into a fresh run folder:

* ``cpu``: one process using every core (``OMP_NUM_THREADS`` = cores);
* ``cpu1``: one process, one thread (on a machine that others use too, the rows with one
  thread per process are the steadier: an OpenMP team of every core stalls whenever one
  core is taken);
* ``glooN``: N processes of cores / N threads each, one gloo group (the same cores, shared out);
* ``cuda``: one process on GPU 0 (bf16 autocast), skipped without CUDA;
* ``ncclN``: N processes, one GPU each, one NCCL group (skipped without N GPUs).

Samples per second are the training rows of the epochs after the first (which pays for
warm-up: kernel selection, CUDA start) over their training time (``train_seconds`` in
``history.json``: forward, backward and step, not validation); the median over the
repetitions (run in turns: repetition 1 of every configuration, then repetition 2, ...) is
reported, with its ratio to the ``cpu`` row. The captioners train on one
CAM run trained first (1 epoch, on the CPU), which the other sections use too. Without ``--data``
a dataset of ``--episodes`` attempts is generated (seed 0) into a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

import bila_sim

CORES = os.cpu_count() or 1


def command(config: str, args: list[str]) -> tuple[list[str], dict]:
    """The command line and environment of one training in configuration ``config``."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cli = ["-m", "bila_model.cli", "train", *args]
    if config.startswith(("gloo", "nccl")):
        n = int(config[4:])
        env["OMP_NUM_THREADS"] = str(max(1, CORES // n))
        if config.startswith("gloo"):
            env["CUDA_VISIBLE_DEVICES"] = ""
        return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={n}", *cli,
                "--device", "cpu" if config.startswith("gloo") else "cuda"], env
    env["OMP_NUM_THREADS"] = "1" if config == "cpu1" else str(CORES)
    return [sys.executable, *cli, "--device", "cuda" if config == "cuda" else "cpu"], env


def train(config: str, args: list[str]) -> None:
    cmd, env = command(config, args)
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-4000:]}")


def throughput(run: Path, n_train: int) -> tuple[float, float, str]:
    """Samples per second and seconds per epoch (training only) of the epochs after the first, and the
    precision the run trained in."""
    epochs = json.loads((run / "history.json").read_text(encoding="utf-8"))["epochs"]
    precision = json.loads((run / "config.json").read_text(encoding="utf-8"))["runtime"][0]["precision"]
    measured = epochs[1:] or epochs
    seconds = sum(e["train_seconds"] for e in measured)
    return n_train * len(measured) / seconds, seconds / len(measured), precision


STEP_METHODS = ("nnfcm", "nnfcm-no-nncm", "nnfcm-no-cam", "rfcm", "sat")
"""The captioners of Table 1 (``nnfcm-no-nncm`` trains as NNFCM does: it differs at decoding only)."""


def _median_ms(seconds: list[float]) -> float:
    return 1e3 * statistics.median(seconds)


def _caption_split(data: Path, cam_run: Path | None) -> tuple:
    """This tree's captioner inputs of the caption split's train and val parts (CaptionData, vocabulary), through
    the CAM of ``cam_run`` (None: the images, what the "w/o CAM" captioner reads)."""
    from bila_model.features import caption_data
    from bila_model.inputs import load_arrays
    from bila_model.runs import load_cam
    from bila_model.vocab import Vocabulary
    from bila_sim.language import tokenize

    splits = bila_sim.DatasetDir(data).splits()["caption"]
    arrays = load_arrays(data, sorted(set(splits["train"]) | set(splits["val"])), progress=False)
    cam = load_cam(cam_run)[0] if cam_run is not None else None
    vocab = Vocabulary.build([tokenize(t, "en") for k in splits["train"] for t in arrays.captions[k]["en"]])
    return {p: caption_data(arrays, cam, splits[p], vocab, "en") for p in ("train", "val")}, vocab


def _time_steps(make_batch, loss_of, model: torch.nn.Module, n: int, steps: int) -> float:
    """Median seconds of a training step as `bila_model.train.fit` takes it (batch 16, Adam), after 3 of warm-up."""
    import numpy as np

    from bila_model.inputs import batches

    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4, fused=True)
    rng = np.random.default_rng(0)
    order = [rows for _ in range(1 + (steps + 3) * 16 // max(n, 1)) for rows in batches(n, 16, rng) if len(rows) == 16]
    model.train()
    seconds = []
    for rows in order[:steps + 3]:
        start = time.perf_counter()
        loss = loss_of(make_batch(rows, rng))["loss"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        seconds.append(time.perf_counter() - start)
    return statistics.median(seconds[3:])


def worker_steps(data: Path, cam_run: Path, steps: int) -> dict[str, float]:
    """Seconds per training step of every captioner method and of the CAM, with this tree's code."""
    from bila_model.inputs import cam_targets, captioner_batch, image_batch, load_arrays, scale_images
    from bila_model.models import CAMLESS_METHODS, CamConfig, CaptionerConfig, CollisionAttentionModel, build_captioner

    inputs = {cam_run: _caption_split(data, cam_run), None: _caption_split(data, None)}
    result = {}
    for method in STEP_METHODS:
        parts, vocab = inputs[None if method in CAMLESS_METHODS else cam_run]
        train = parts["train"]
        torch.manual_seed(0)
        model = build_captioner(method, CaptionerConfig(vocab_size=len(vocab)))

        def make_batch(rows, rng, train=train):
            return captioner_batch(train, rows, [int(rng.integers(len(train.tokens[i]))) for i in rows])

        result[method] = _time_steps(make_batch, model, model, len(train.index), steps)
    splits = bila_sim.DatasetDir(data).splits()["cam"]
    arrays = load_arrays(data, sorted(set().union(*splits.values())), progress=False)
    rows = arrays.rows(splits["train"])
    torch.manual_seed(0)
    cam = CollisionAttentionModel(CamConfig())

    def cam_batch(r, rng):
        return image_batch(arrays, rows[r]), cam_targets(arrays, rows[r])

    def cam_loss(batch):
        images, targets = batch
        return cam.loss(cam(scale_images(images)), targets)

    result["cam"] = _time_steps(cam_batch, cam_loss, cam, len(rows), steps)
    return result


def worker_stages(data: Path, cam_run: Path) -> dict[str, float]:
    """Seconds of a captioner run's stages besides its epochs, with this tree's code."""
    import shutil

    from bila_model.inputs import batches, captioner_batch, load_arrays
    from bila_model.models import CaptionerConfig, build_captioner
    from bila_model.train import build_datastore

    copy = Path(tempfile.mkdtemp(prefix="bila-bench-stages-")) / "data"
    shutil.copytree(data, copy, ignore=shutil.ignore_patterns(".cache"))
    splits = bila_sim.DatasetDir(copy).splits()
    load_arrays(copy, sorted(set().union(*splits["cam"].values())), progress=False)  # the CAM's run
    start = time.perf_counter()
    load_arrays(copy, sorted(set().union(*splits["caption"].values())), progress=False)
    result = {"arrays of the caption split": time.perf_counter() - start}
    shutil.rmtree(copy.parent)
    start = time.perf_counter()
    parts, vocab = _caption_split(data, cam_run)
    result["CAM features, train + val"] = time.perf_counter() - start
    torch.manual_seed(0)
    model = build_captioner("nnfcm", CaptionerConfig(vocab_size=len(vocab))).eval()
    start = time.perf_counter()
    with torch.no_grad():
        for rows in batches(len(parts["val"].index), 16, None):
            model(captioner_batch(parts["val"], rows))
    result["validation pass"] = time.perf_counter() - start
    start = time.perf_counter()
    build_datastore(model, parts["train"])
    result["NNCM datastore"] = time.perf_counter() - start
    return result


def run_worker(code: Path, section: str, data: Path, cam_run: Path, steps: int, threads: int) -> dict[str, float]:
    """One section's timings with the code of tree ``code``, in a process of its own."""
    env = {**os.environ, "PYTHONPATH": str(code), "OMP_NUM_THREADS": str(threads)}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", section, "--data", str(data),
           "--cam-run", str(cam_run), "--steps", str(steps)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=code)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} (PYTHONPATH={code}) failed:\n{done.stderr[-4000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare(section: str, trees: dict[str, Path], data: Path, cam_run: Path, steps: int, threads: int,
            repeats: int) -> dict[str, dict[str, float]]:
    """Median seconds of each timing of ``section`` per tree, the trees run in turns ``repeats`` times (in
    the opposite order every other time, so that neither always runs first)."""
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
    for repeat in range(repeats):
        for name in (list(trees) if repeat % 2 == 0 else list(trees)[::-1]):
            runs[name].append(run_worker(trees[name], section, data, cam_run, steps, threads))
    return {name: {k: statistics.median(r[k] for r in results) for k in results[0]}
            for name, results in runs.items()}


def print_steps(times: dict[str, dict[str, float]]) -> None:
    base = times.get("baseline")
    print("| method | ms per training step (batch 16) | samples/s | ratio of speed to the baseline tree |")
    print("|---|---|---|---|")
    for method, seconds in times["this tree"].items():
        ratio = f"{base[method] / seconds:.2f} ({_median_ms([base[method]]):.0f} ms there)" if base else ""
        print(f"| {method} | {_median_ms([seconds]):.0f} | {16 / seconds:.1f} | {ratio} |", flush=True)


def print_stages(times: dict[str, dict[str, float]]) -> None:
    base = times.get("baseline")
    print("| stage of a captioner run | s, this tree | s, baseline tree | ratio of speed |")
    print("|---|---|---|---|")
    for stage, seconds in times["this tree"].items():
        there = f"{base[stage]:.2f} | {base[stage] / seconds:.2f}" if base else " | "
        print(f"| {stage} | {seconds:.2f} | {there} |", flush=True)


def print_throughput(args: argparse.Namespace, root: Path, data: Path, cam: Path, n_train: dict[str, int]) -> None:
    gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
    configs = [c for c in args.configs if not (c == "cuda" and gpus < 1 or c.startswith("nccl") and gpus < int(c[4:]))]
    print(f"Through the command line: {args.epochs} epochs per run (the first not measured), median of "
          f"{args.repeats} runs")
    print("| model | configuration | processes x threads | samples/s | s per epoch | ratio to 1 CPU process |")
    print("|---|---|---|---|---|---|")
    for model in args.models:
        results: dict[str, list] = {config: [] for config in configs}
        for repeat in range(args.repeats):  # in turns, so that a busy spell hits every configuration alike
            for config in configs:
                out = root / f"{model}-{config}-{repeat}"
                what = (["cam"] if model == "cam" else ["captioner", "--cam", str(cam), "--method", "nnfcm"])
                train(config, [*what, "--data", str(data), "--out", str(out), "--epochs", str(args.epochs)])
                results[config].append(throughput(out, n_train[model]))
        base = statistics.median(r[0] for r in results["cpu"]) if "cpu" in results else None
        for config, runs in results.items():
            rate = statistics.median(r[0] for r in runs)
            epoch = statistics.median(r[1] for r in runs)
            precision = runs[0][2]
            shape = {"cpu": f"1 x {CORES}", "cpu1": "1 x 1", "cuda": "1 x GPU"}.get(config, (
                f"{config[4:]} x {max(1, CORES // int(config[4:]))}" if config.startswith("gloo")
                else f"{config[4:]} x GPU"))
            label = {"cpu": "1 process, CPU", "cpu1": "1 process, CPU, 1 thread",
                     "cuda": f"1 process, CUDA ({precision})"}.get(
                config, f"{config[4:]} gloo processes, CPU" if config.startswith("gloo")
                else f"{config[4:]} NCCL processes, CUDA ({precision})")
            ratio = f"{rate / base:.2f}" if base else ""
            print(f"| {model} | {label} | {shape} | {rate:.1f} | {epoch:.2f} | {ratio} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="dataset folder (default: generate --episodes attempts)")
    parser.add_argument("--episodes", type=int, default=192)
    parser.add_argument("--sections", nargs="+", default=["steps", "stages", "throughput"],
                        choices=["steps", "stages", "throughput"])
    parser.add_argument("--baseline", type=Path, help="a worktree of the revision to compare with (steps, stages)")
    parser.add_argument("--threads", type=int, default=CORES, help="torch threads of the steps and stages")
    parser.add_argument("--steps", type=int, default=20, help="training steps timed per method")
    parser.add_argument("--epochs", type=int, default=3, help="epochs per training (the first is not measured)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--configs", nargs="+", default=["cpu", "cpu1", "gloo2", "cuda"])
    parser.add_argument("--models", nargs="+", default=["cam", "nnfcm"], choices=["cam", "nnfcm"])
    parser.add_argument("--workers", type=int, default=CORES, help="generation workers")
    parser.add_argument("--worker", choices=["steps", "stages"], help=argparse.SUPPRESS)  # one tree's timings
    parser.add_argument("--cam-run", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        work = worker_steps(Path(args.data), args.cam_run, args.steps) if args.worker == "steps" else (
            worker_stages(Path(args.data), args.cam_run))
        print(json.dumps(work))
        return
    with tempfile.TemporaryDirectory(prefix="bila-bench-train-") as tmp:
        root = Path(tmp)
        data = Path(args.data) if args.data else root / "data"
        if not args.data:
            bila_sim.generate(data, args.episodes, args.workers, 0, bila_sim.GeneratorConfig(), progress=False)
        splits = bila_sim.DatasetDir(data).splits()
        n_train = {"cam": len(splits["cam"]["train"]), "nnfcm": len(splits["caption"]["train"])}
        cam = root / "cam-for-captioners"
        train("cpu", ["cam", "--data", str(data), "--out", str(cam), "--epochs", "1"])  # also fills the cache
        load = os.getloadavg()[0]
        gpu = f", {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ""
        print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {CORES} cores{gpu}, torch {torch.__version__}, "
              f"Python {platform.python_version()}, load average {load:.1f} at the start")
        print(f"{data.name}: {n_train['cam']} CAM / {n_train['nnfcm']} captioning training episodes, global batch 16")
        trees = {"this tree": Path(__file__).resolve().parents[1]}
        if args.baseline:
            revision = subprocess.run(["git", "-C", str(args.baseline), "rev-parse", "--short", "HEAD"],
                                      capture_output=True, text=True).stdout.strip()
            trees["baseline"] = args.baseline.resolve()
            print(f"baseline tree: {args.baseline} at {revision}")
        if "steps" in args.sections:
            print(f"\nTraining steps: {args.threads} torch thread(s), median of {args.steps} steps, then of "
                  f"{args.repeats} runs in turns")
            print_steps(compare("steps", trees, data, cam, args.steps, args.threads, args.repeats))
        if "stages" in args.sections:
            print(f"\nA captioner run's stages besides its epochs: {args.threads} torch thread(s), median of "
                  f"{args.repeats} runs in turns")
            print_stages(compare("stages", trees, data, cam, args.steps, args.threads, args.repeats))
        if "throughput" in args.sections:
            print()
            print_throughput(args, root, data, cam, n_train)
        print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
