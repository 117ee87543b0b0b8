"""Training under torchrun: 2 gloo processes on the CPU reach one process's per-epoch losses, resume
exactly (also with another number of processes), rank 0 alone writes; the same seed gives the same bits.

Why the comparisons use dropout 0: dropout masks are drawn per process and cannot be one
process's masks (runs with dropout are alike in distribution, not equal). BatchNorm (the
CAM's) needs nothing of the kind: under several processes it normalises with the statistics
of the whole batch (`bila_model.distributed.GlobalBatchNorm`), so the CAM is compared too.
Batches of 3 split unevenly (2 + 1), and the last batch of an epoch leaves rank 1 with no row at
all (the tiny dataset has 19 CAM and 13 captioning training episodes: 3 x 6 + 1 and 3 x 4 + 1).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
from inputs import random_inputs

from bila_model.distributed import Shard, split_sizes
from bila_model.models import CamConfig, build_captioner
from bila_model.models.captioner import CaptionerConfig
from bila_model.train import TrainOptions, epoch_seed, train_cam, train_captioner

CAM_OPTIONS = TrainOptions(epochs=2, batch_size=3)
CAPTIONER_OPTIONS = TrainOptions(epochs=2, batch_size=3)
NO_DROPOUT_CAM = CamConfig(dropout=0.0)
NO_DROPOUT = {"dropout": 0.0}
TOLERANCE = 1e-4

WORKER = textwrap.dedent("""
    import json, sys
    from bila_model.distributed import session
    from bila_model.models import CamConfig
    from bila_model.train import TrainOptions, train_cam, train_captioner

    data, cam1, jobs = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
    results = []
    with session("cpu") as context:  # one process group for every job of this launch
        for job in jobs:
            options = TrainOptions(epochs=2, batch_size=job["batch_size"])
            if job["kind"] == "cam":
                out = train_cam(data, job["out"], options, progress=False, device="cpu",
                                cam_config=CamConfig(dropout=0.0), stop_after=job.get("stop_after"))
            else:
                out = train_captioner(data, cam1, job["out"], options, job.get("method", "nnfcm"), progress=False,
                                      device="cpu",
                                      captioner_config={"dropout": 0.0}, stop_after=job.get("stop_after"))
            results.append(out)
        print("RESULT " + json.dumps({"rank": context.rank, "world": context.world, "results": results}))
""")


def torchrun(*args: str, nproc: int = 2, timeout: int = 400) -> subprocess.CompletedProcess:
    """``python -m torch.distributed.run --standalone --nproc_per_node N ARGS`` (CPU only, gloo)."""
    env = {**os.environ, "CUDA_VISIBLE_DEVICES": ""}
    done = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}",
                           *args], capture_output=True, text=True, timeout=timeout, env=env)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-6000:]
    return done


def epochs(run: Path) -> list[dict]:
    return json.loads((run / "history.json").read_text(encoding="utf-8"))["epochs"]


def losses(run: Path) -> list[dict[str, float]]:
    """Per-epoch train and validation terms (no timings)."""
    return [{k: v for k, v in row.items() if k.startswith(("train_", "val_")) and k != "train_seconds"}
            for row in epochs(run)]


def state(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)


def same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def ddp(tiny_data, tmp_path_factory) -> Path:
    """One launch of 2 processes training the CAM and NNFCM (uninterrupted, and stopped after epoch 1
    then resumed), beside one process training the same in this one; all with dropout 0."""
    root = tmp_path_factory.mktemp("ddp")
    train_cam(tiny_data, root / "cam1", CAM_OPTIONS, progress=False, device="cpu", cam_config=NO_DROPOUT_CAM)
    jobs = [{"kind": "cam", "out": str(root / "cam2"), "batch_size": 3},
            {"kind": "cam", "out": str(root / "cam2r"), "batch_size": 3, "stop_after": 1},
            {"kind": "cam", "out": str(root / "cam2r"), "batch_size": 3},
            {"kind": "cam", "out": str(root / "cam-mixed"), "batch_size": 3, "stop_after": 1},
            {"kind": "captioner", "out": str(root / "cap2"), "batch_size": 3},
            {"kind": "captioner", "out": str(root / "cap2r"), "batch_size": 3, "stop_after": 1},
            {"kind": "captioner", "out": str(root / "cap2r"), "batch_size": 3}]
    worker = root / "worker.py"
    worker.write_text(WORKER, encoding="utf-8")
    done = torchrun(str(worker), str(tiny_data), str(root / "cam1"), json.dumps(jobs))
    results = sorted((json.loads(line[len("RESULT "):]) for line in done.stdout.splitlines()
                      if line.startswith("RESULT ")), key=lambda r: r["rank"])
    (root / "results.json").write_text(json.dumps(results), encoding="utf-8")
    train_captioner(tiny_data, root / "cam1", root / "cap1", CAPTIONER_OPTIONS, progress=False, device="cpu",
                    captioner_config=NO_DROPOUT)
    return root


def _close(one: list[dict], two: list[dict]) -> float:
    assert len(one) == len(two) == 2 and [r.keys() for r in one] == [r.keys() for r in two]
    return max(abs(a[k] - b[k]) for a, b in zip(one, two, strict=True) for k in a)


def test_two_gloo_processes_reach_the_losses_of_one(ddp):
    cam, cap = _close(losses(ddp / "cam1"), losses(ddp / "cam2")), _close(losses(ddp / "cap1"), losses(ddp / "cap2"))
    assert cam < TOLERANCE and cap < TOLERANCE, (cam, cap)
    assert {"train_ce", "train_nce", "val_ce", "val_nce"} <= set(losses(ddp / "cap2")[0])
    for one, two in (("cam1", "cam2"), ("cap1", "cap2")):  # the weights, too, up to float noise
        a, b = state(ddp / one / "best.pt"), state(ddp / two / "best.pt")
        assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-3) for k in a), one
    store1, store2 = (torch.load(ddp / c / "datastore.pt", weights_only=True) for c in ("cap1", "cap2"))
    assert torch.equal(store1["values"], store2["values"])
    assert torch.allclose(store1["keys"], store2["keys"], atol=1e-3)


def test_rank_0_alone_writes_and_reports_and_the_config_records_the_world(ddp):
    results = json.loads((ddp / "results.json").read_text())
    assert [r["rank"] for r in results] == [0, 1] and all(r["world"] == 2 for r in results)
    main, other = results[0]["results"], results[1]["results"]
    assert main[0]["auroc"] is not None and main[1] == {"paused_after_epoch": 1} and main[4]["epochs"] == 2
    assert other == [{}, {"paused_after_epoch": 1}, {}, {"paused_after_epoch": 1}, {}, {"paused_after_epoch": 1},
                     {}]
    config = json.loads((ddp / "cam2" / "config.json").read_text())
    (session,) = config["runtime"]
    assert session["world_size"] == 2 and session["backend"] == "gloo" and session["device"] == "cpu"
    assert session["precision"] == "fp32" and session["first_epoch"] == 1
    assert {"torch", "numpy", "bila", "python"} <= set(session) and session["torch"] == torch.__version__
    assert not list(ddp.glob("**/*.tmp-*"))  # checkpoints are written through a temporary file


def test_a_stopped_run_resumes_under_torchrun_to_the_same_bits(ddp):
    for whole, resumed in (("cam2", "cam2r"), ("cap2", "cap2r")):
        for name in ("best.pt", "last.pt"):
            a, b = state(ddp / whole / name), state(ddp / resumed / name)
            assert same_weights(a.get("model", a), b.get("model", b)), (resumed, name)
        assert losses(ddp / whole) == losses(ddp / resumed)
        sessions = json.loads((ddp / resumed / "config.json").read_text())["runtime"]
        assert [s["first_epoch"] for s in sessions] == [1, 2]


def test_a_run_started_on_two_processes_resumes_on_one(ddp, tiny_data):
    run = ddp / "cam-mixed"
    assert not (run / "history.json").exists()  # paused after epoch 1: not finished
    train_cam(tiny_data, run, CAM_OPTIONS, progress=False, device="cpu", cam_config=NO_DROPOUT_CAM)
    assert _close(losses(ddp / "cam1"), losses(run)) < TOLERANCE
    sessions = json.loads((run / "config.json").read_text())["runtime"]
    assert [(s["world_size"], s["first_epoch"]) for s in sessions] == [(2, 1), (1, 2)]


def test_the_same_seed_gives_bit_identical_weights(tiny_data, tmp_path):
    """Two runs of the same command and seed, dropout on: the same bytes; a run stopped after its first
    epoch and resumed reaches the same bytes too (the model is seeded before it is built, and each
    epoch's generator from the seed). The first run decodes the episodes, the others read the cache
    it leaves: both must hand the model the same tensors, memory layout included."""
    data = tmp_path / "data"
    shutil.copytree(tiny_data, data, ignore=shutil.ignore_patterns(".cache"))
    options = TrainOptions(epochs=2, batch_size=8)
    for name in ("a", "b"):
        train_cam(data, tmp_path / name, options, progress=False, device="cpu")
    train_cam(data, tmp_path / "c", options, progress=False, device="cpu", stop_after=1)
    train_cam(data, tmp_path / "c", options, progress=False, device="cpu")
    best = [(tmp_path / name / "best.pt").read_bytes() for name in "abc"]
    assert best[0] == best[1] == best[2]
    assert same_weights(state(tmp_path / "a" / "last.pt")["model"], state(tmp_path / "c" / "last.pt")["model"])
    other = tmp_path / "seed1"
    train_cam(data, other, TrainOptions(epochs=1, batch_size=8, seed=1), progress=False, device="cpu")
    assert not same_weights(state(tmp_path / "a" / "best.pt"), state(other / "best.pt"))


def test_the_command_line_trains_under_torchrun_and_only_rank_0_prints(tiny_data, tmp_path):
    run = tmp_path / "cam"
    done = torchrun("-m", "bila_model.cli", "train", "cam", "--data", str(tiny_data), "--out", str(run),
                    "--epochs", "1", "--limit", "8", "--device", "cpu")
    assert done.stdout.count("trained cam into") == 1 and "on 2 processes (gloo)" in done.stdout
    assert json.loads((run / "config.json").read_text())["runtime"][0]["world_size"] == 2
    bad = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                          "-m", "bila_model.cli", "train", "cam", "--data", str(tiny_data), "--out", str(run),
                          "--epochs", "2", "--device", "cpu"], capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0  # another configuration in the folder: every rank stops, rank 0 says why
    assert bad.stderr.count("holds a run with another configuration") == 1


def test_shards_split_a_batch_into_contiguous_nearly_equal_parts():
    assert split_sizes(5, 2) == (3, 2) and split_sizes(1, 2) == (1, 0) and split_sizes(8, 3) == (3, 3, 2)
    shards = [Shard(r, split_sizes(7, 3)) for r in range(3)]
    assert [(s.start, s.stop) for s in shards] == [(0, 3), (3, 5), (5, 7)] and shards[0].total == 7
    batch = {"x": torch.arange(7)}
    assert torch.equal(torch.cat([s.rows(batch)["x"] for s in shards]), batch["x"])
    assert float(Shard(0, (3, 2)).share(torch.tensor(6.0), 5)) == pytest.approx(2 * 6.0 / 5)
    assert epoch_seed(0, 0, 0) != epoch_seed(0, 1, 0) != epoch_seed(0, 1, 1)


@pytest.mark.parametrize("method", ["nnfcm", "nnfcm-no-cam", "rfcm", "sat"])
def test_every_parameter_gets_a_gradient_also_from_an_empty_batch(method):
    """DDP (without find_unused_parameters) needs every parameter in every step's graph, also on a rank
    whose share of a last batch is empty; SAT, which never reads its obstacle tokens, says so instead."""
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    model = build_captioner(method, CaptionerConfig(vocab_size=12, d_model=48, heads=2, ff=96, dropout=0.0))

    def batch(b: int) -> dict:
        return {**random_inputs(b, g, pixels=method == "nnfcm-no-cam"),
                "tokens": torch.tensor([[1, 5, 6, 2]]).repeat(b, 1)}

    unused = {"tokens.obstacle_proj.weight", "tokens.obstacle_proj.bias"} if method == "sat" else set()
    assert getattr(model, "ddp_find_unused_parameters", False) == bool(unused)
    for rows in (3, 0):
        model.zero_grad(set_to_none=True)
        model(batch(rows))["loss"].nan_to_num().backward()  # one process's mean over no rows is NaN
        assert {n for n, p in model.named_parameters() if p.grad is None} == unused, rows
        assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


@pytest.mark.slow
def test_a_killed_torchrun_run_resumes_to_the_bits_of_an_uninterrupted_one(tiny_data, tmp_path):
    """SIGKILL the whole torchrun job once it has written a checkpoint (wherever it is then), re-run the
    same command: the weights are those of a run never interrupted (dropout on, 2 processes)."""
    def command(run: Path) -> list[str]:
        return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m",
                "bila_model.cli", "train", "cam", "--data", str(tiny_data), "--out", str(run), "--epochs", "3",
                "--device", "cpu"]

    torchrun(*command(tmp_path / "whole")[4:])
    run = tmp_path / "killed"
    job = subprocess.Popen(command(run), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not (run / "last.pt").exists() and job.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        if job.poll() is None:
            os.killpg(job.pid, signal.SIGKILL)
        job.wait()
    torchrun(*command(run)[4:])
    for name in ("best.pt", "last.pt"):
        a, b = state(tmp_path / "whole" / name), state(run / name)
        assert same_weights(a.get("model", a), b.get("model", b)), name
