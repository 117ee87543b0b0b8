"""Futures (``bila-sim futures``): rollouts under the execution noise, byte-identical however they are made.

A 12-episode dataset in 3 shards of 4 gets 3 noisy rollouts per episode. Every comparison of two
ways of making the futures is of the sha256 of every file of the futures folder.
"""

import dataclasses
import hashlib
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from bila_sim.config import GeneratorConfig
from bila_sim.data import DatasetDir, validate
from bila_sim.data.futures import futures, wanted_rollouts
from bila_sim.data.generate import generate
from bila_sim.data.replay import replay
from bila_sim.episode.futures import FuturesOptions, future_facts, probabilities, rollout_noise
from bila_sim.errors import ConfigError, DatasetError

EPISODES, SEED, ROLLOUTS = 12, 5, 3
SMALL = dataclasses.replace(GeneratorConfig(), dataset=dataclasses.replace(GeneratorConfig().dataset, shard_size=4))


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _copy(source: Path, target: Path) -> Path:
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("futures"))
    return target


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("futures") / "ds"
    generate(out, EPISODES, 2, SEED, SMALL, progress=False)
    return out


@pytest.fixture(scope="module")
def reference(dataset, tmp_path_factory) -> Path:
    """The dataset with its futures made by 2 local workers: what every other way must equal."""
    out = _copy(dataset, tmp_path_factory.mktemp("reference") / "ds")
    futures(out, ROLLOUTS, workers=2, progress=False)
    return out


def test_the_futures_are_whole_valid_and_replayable(reference):
    data = DatasetDir(reference)
    lines = validate(reference)
    assert any(line.startswith(f"futures: {EPISODES} episodes, {EPISODES * ROLLOUTS} noisy rollouts") for line in lines)
    options = FuturesOptions()
    for k in range(EPISODES):
        record = data.record(k)
        f = record.futures
        assert f is not None and [r.index for r in f.rollouts] == list(range(ROLLOUTS + 1))
        assert f.rollouts[0].outcomes == tuple(dataclasses.replace(o, impulse=0.0, speed=0.0) for o in record.outcomes)
        assert np.array_equal(f.rollouts[2].noise, np.float32(rollout_noise(SEED, k, 2, options)))
        assert f.probabilities == probabilities(future_facts(r.outcomes) for r in f.noisy)
        assert 0.0 <= f.p("collision") <= 1.0
    report = replay(reference, 3, rollout=ROLLOUTS)
    assert report.agrees and report.rollout == ROLLOUTS, report.lines()


def test_one_worker_gives_the_same_bytes(dataset, reference, tmp_path):
    out = _copy(dataset, tmp_path / "ds")
    futures(out, ROLLOUTS, workers=1, progress=False)
    assert _digests(out / "futures") == _digests(reference / "futures")


def test_more_rollouts_later_keep_the_first_ones(dataset, reference, tmp_path):
    """Asking for 1, then 3 noisy rollouts gives the bytes of asking for 3 at once; asking for fewer later
    changes nothing, and neither does running again."""
    out = _copy(dataset, tmp_path / "ds")
    futures(out, 1, workers=2, progress=False)
    one = DatasetDir(out).futures(7)
    assert one is not None and len(one.rollouts) == 2
    futures(out, ROLLOUTS, workers=2, progress=False)
    assert _digests(out / "futures") == _digests(reference / "futures")
    summary = futures(out, 1, workers=2, progress=False)
    assert summary.stats.rollouts == 0 and _digests(out / "futures") == _digests(reference / "futures")


def test_a_split_gets_its_rollouts_and_the_rest_none(dataset, tmp_path):
    out = _copy(dataset, tmp_path / "ds")
    data = DatasetDir(out)
    test = set(data.splits()["cam"]["test"])
    assert set(wanted_rollouts(data, 2, ["cam/test"])) == test
    futures(out, 2, ["cam/test"], workers=2, progress=False)
    have = {k for k in range(EPISODES) if data.futures(k) is not None}
    assert have == test
    assert "futures: " + f"{len(test)} episodes" in "\n".join(validate(out))


def test_kill_9_then_the_same_command_gives_the_same_bytes(dataset, reference, tmp_path):
    out = _copy(dataset, tmp_path / "ds")
    args = [sys.executable, "-m", "bila_sim.cli", "futures", str(out), "--rollouts", str(ROLLOUTS), "--workers", "2"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / "futures").glob("shard-*.h5")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the whole group: main process and workers
    proc.wait()
    assert not (out / "futures" / "manifest.json").exists()
    with pytest.raises(DatasetError, match="futures run was interrupted"):
        validate(out)
    done = subprocess.run(args, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert _digests(out / "futures") == _digests(reference / "futures")


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs bila[ray]")
def test_ray_gives_the_local_pools_bytes(dataset, reference, tmp_path):
    """In a process of its own, as tests/sim/test_ray.py does: Ray must not live on in this one."""
    out = _copy(dataset, tmp_path / "ds")
    done = subprocess.run([sys.executable, "-m", "bila_sim.cli", "futures", str(out), "--rollouts", str(ROLLOUTS),
                           "--workers", "2", "--ray"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "ray: 2 actors on 1 node(s)" in done.stdout
    assert _digests(out / "futures") == _digests(reference / "futures")


def test_validate_catches_a_changed_probability_and_a_stale_file(reference, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    path = out / "futures" / "shard-00001.h5"
    with h5py.File(path, "r+") as f:
        f["probabilities/p"][0] = np.float32(f["probabilities/p"][0]) + np.float32(0.5)
    manifest = json.loads((out / "futures" / "manifest.json").read_text())
    for entry in manifest["files"]:
        entry["sha256"] = hashlib.sha256((out / entry["file"]).read_bytes()).hexdigest()
    (out / "futures" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="shard-00001.h5: episode .*probabilities"):
        validate(out)
    with h5py.File(path, "r+") as f:
        f.attrs["shard_sha256"] = "0" * 64
    with pytest.raises(DatasetError, match="made for other bytes"):
        DatasetDir(out).futures(5)


def test_bad_requests_are_one_line_errors(reference):
    with pytest.raises(ConfigError, match="--split 'cam/nope'.*valid ones are: .*cam/test"):
        futures(reference, 1, ["cam/nope"], progress=False)
    with pytest.raises(ConfigError, match="--rollouts 300"):
        futures(reference, 300, progress=False)
    with pytest.raises(DatasetError, match="rollouts 0 to 3"):
        replay(reference, 0, rollout=9)
    done = subprocess.run([sys.executable, "-m", "bila_sim.cli", "futures", str(reference / "nowhere")],
                          capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "is not a folder" in done.stderr
