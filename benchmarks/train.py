"""Training throughput: samples per second of the CAM and NNFCM, 1 process against 2 gloo processes on
the CPU, and on CUDA where there is a GPU.

Run: ``.venv/bin/python benchmarks/train.py [--data DIR | --episodes 192] [--epochs 3] [--repeats 3]
[--configs cpu gloo2 cuda] [--models cam nnfcm]``

Every configuration trains through the command line, as a user would (``bila-model train``, under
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
CAM run trained first (1 epoch, on the CPU). Without ``--data`` a dataset of ``--episodes``
attempts is generated (seed 0) into a temporary folder.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="dataset folder (default: generate --episodes attempts)")
    parser.add_argument("--episodes", type=int, default=192)
    parser.add_argument("--epochs", type=int, default=3, help="epochs per training (the first is not measured)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--configs", nargs="+", default=["cpu", "cpu1", "gloo2", "cuda"])
    parser.add_argument("--models", nargs="+", default=["cam", "nnfcm"], choices=["cam", "nnfcm"])
    parser.add_argument("--workers", type=int, default=CORES, help="generation workers")
    args = parser.parse_args()
    gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
    configs = [c for c in args.configs if not (c == "cuda" and gpus < 1 or c.startswith("nccl") and gpus < int(c[4:]))]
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
        print(f"{data.name}: {n_train['cam']} CAM / {n_train['nnfcm']} captioning training episodes, global batch 16, "
              f"{args.epochs} epochs per run (the first not measured), median of {args.repeats} runs")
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
        print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
