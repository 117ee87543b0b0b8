"""Generation on Ray (``bila-sim generate --ray``) against the local pool, and ``--part`` that gathers itself.

The Ray tests run a real local Ray instance of 2 CPUs (what ``--ray`` with no address starts) on a
small dataset: 24 attempts in 4 shards of 6. Every comparison is of the sha256 of every file.
"""

import dataclasses
import hashlib
import importlib.util
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bila_sim.config import GeneratorConfig
from bila_sim.data import ray_backend, ray_cluster
from bila_sim.data.generate import generate

EPISODES, SEED, SHARD_SIZE = 24, 3, 6
SHARDS = [f"shard-{s:05d}.h5" for s in range(EPISODES // SHARD_SIZE)]
SMALL = dataclasses.replace(GeneratorConfig(), dataset=dataclasses.replace(GeneratorConfig().dataset,
                                                                           shard_size=SHARD_SIZE))
needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs bila[ray]")


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, str]:
    """The local pool's dataset (2 workers): what every other way of making it must equal."""
    out = tmp_path_factory.mktemp("local") / "ds"
    generate(out, EPISODES, 2, SEED, SMALL, progress=False)
    digests = _digests(out)
    assert sorted(digests) == sorted([*SHARDS, "manifest.json", "splits.json"])
    return digests


@pytest.fixture
def config_file(tmp_path) -> Path:
    path = tmp_path / "small.json"
    path.write_text(json.dumps({"dataset": {"shard_size": SHARD_SIZE}}))
    return path


def _command(out: Path, config: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "bila_sim.cli", "generate", "--out", str(out), "--episodes", str(EPISODES),
            "--workers", "2", "--seed", str(SEED), "--config", str(config), *extra]


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        tree.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    return tree


def _shard_workers(root: int, busy: bool) -> list[int]:
    """Process ids of the Ray shard actors below ``root`` (busy: running a shard now), by process title."""
    tree, found, todo = _children(), [], [root]
    while todo:
        for child in tree.get(todo.pop(), []):
            todo.append(child)
            try:
                title = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")[0].decode()
            except OSError:
                continue
            if title.startswith("ray::ShardWorker") and (not busy or title.startswith("ray::ShardWorker.run")):
                found.append(child)
    return found


def _wait_for(condition, seconds: float = 180):
    deadline = time.time() + seconds
    while time.time() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError("timed out")


def _end_group(proc: subprocess.Popen) -> None:
    """Whatever the run left (Ray's agents outlive a driver killed with -9 for a while): its session, by id."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _python(tmp_path: Path, code: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``code`` run as a script in a fresh interpreter: Ray is started and stopped there, not in the test
    session (whose later tests fork worker pools)."""
    script = tmp_path / "script.py"
    script.write_text(code)
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=env)


@needs_ray
def test_ray_makes_the_local_pools_bytes(reference, tmp_path):
    """The driver's environment has no MUJOCO_GL (so neither has the local Ray instance it starts): the
    actors set it themselves before they import mujoco, or they could not render without a screen."""
    out = tmp_path / "ds"
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "LP_NUM_THREADS", "PYOPENGL_PLATFORM")}
    done = _python(tmp_path, f"""
import dataclasses, ray
from bila_sim.config import GeneratorConfig
from bila_sim.data.generate import generate
config = GeneratorConfig()
config = dataclasses.replace(config, dataset=dataclasses.replace(config.dataset, shard_size={SHARD_SIZE}))
summary = generate({str(out)!r}, {EPISODES}, 2, {SEED}, config, progress=False, ray_address="local")
print(summary.generated, summary.lines()[-1], ray.is_initialized(), sep="\\n")
""", env)
    assert done.returncode == 0, done.stderr
    generated, ray_line, still_connected = done.stdout.splitlines()[-3:]
    assert int(generated) == EPISODES and ray_line.startswith("ray: 2 actors on 1 node(s)")
    assert still_connected == "False"  # the local instance it started is shut down
    assert _digests(out) == reference


@needs_ray
def test_kill_9_of_the_driver_then_the_same_command_resumes(reference, tmp_path, config_file):
    out = tmp_path / "ds"
    proc = subprocess.Popen(_command(out, config_file, "--ray"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _wait_for(lambda: list(out.glob("shard-*.h5")))
        os.kill(proc.pid, signal.SIGKILL)  # the driver alone, as `kill -9 PID` does
        proc.wait()
        made = sorted(p.name for p in out.glob("shard-*.h5"))
        assert 1 <= len(made) < len(SHARDS) and not (out / "manifest.json").exists()
    finally:
        _end_group(proc)
    done = subprocess.run(_command(out, config_file, "--ray"), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    run_now = int(re.search(r"\((\d+) run now", done.stdout).group(1))
    assert run_now == EPISODES - SHARD_SIZE * len(made)  # only the missing shards were made again
    assert not list(out.glob("*.tmp-*")) and _digests(out) == reference


@needs_ray
def test_a_killed_ray_worker_has_its_shard_redone(reference, tmp_path, config_file):
    out = tmp_path / "ds"
    proc = subprocess.Popen(_command(out, config_file, "--ray"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        victim = _wait_for(lambda: _shard_workers(proc.pid, busy=True))[0]
        os.kill(victim, signal.SIGKILL)  # mid-shard: it has started running one
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        _end_group(proc)
    assert proc.returncode == 0, stderr
    assert "1 worker restart(s)" in stdout, stdout
    assert not list(out.glob("*.tmp-*")) and _digests(out) == reference


@needs_ray
def test_a_job_whose_actor_dies_for_good_moves_to_a_new_actor(tmp_path):
    deaths = ray_backend.MAX_TASK_RETRIES + 1  # one more than Ray retries a task on its restarted actor
    done = _python(tmp_path, f"""
import os, time
from pathlib import Path
from bila_sim.data import connect_ray, ray_backend


def dies_until(job, workdir, tick):  # its process dies (as if killed) on its first `deaths` attempts
    counter, deaths = job
    attempt = int(counter.read_text()) if counter.exists() else 0
    counter.write_text(str(attempt + 1))
    if attempt < deaths:
        os._exit(1)
    tick(1)
    return attempt

with connect_ray("local", 1) as ray, ray_backend.ActorPool(ray, 1) as pool:
    (job, attempt), = pool.run(dies_until, [(Path({str(tmp_path / "attempts")!r}), {deaths})])
    while pool.done() != 1:  # its tick reaches the progress actor (sent without waiting)
        time.sleep(0.05)
print(attempt, pool.report.requeued, pool.report.actors)
""")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-3:] == [str(deaths), "1", "1"]


def test_parts_run_at_once_write_the_index_themselves(reference, tmp_path, config_file):
    """Two scheduler tasks (``--part 0/2`` and ``1/2``) into one shared folder, at the same time, and no
    gather step: the one that finishes last finds every shard and writes the manifest and splits."""
    out = tmp_path / "ds"
    runs = [subprocess.Popen(_command(out, config_file, "--part", f"{i}/2"), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for i in range(2)]
    outputs = [run.communicate(timeout=300) for run in runs]
    assert all(run.returncode == 0 for run in runs), outputs
    assert any("wrote the manifest and splits" in stdout for stdout, _ in outputs), outputs
    assert not list(out.glob("*.tmp-*")) and _digests(out) == reference


def test_a_part_that_finds_shards_missing_writes_no_index_and_says_which(reference, tmp_path):
    out = tmp_path / "ds"
    summary = generate(out, EPISODES, 1, SEED, SMALL, progress=False, part=(0, 2))
    assert summary.missing == SHARDS[1::2] and not (out / "manifest.json").exists()
    summary = generate(out, EPISODES, 1, SEED, SMALL, progress=False, part=(1, 2))
    assert summary.missing == [] and summary.splits
    assert _digests(out) == reference


@needs_ray
def test_an_address_where_no_cluster_answers_is_one_line_at_once(tmp_path, config_file):
    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    done = subprocess.run(_command(tmp_path / "ds", config_file, "--ray", f"127.0.0.1:{port}"), capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and "no Ray cluster answers there" in done.stderr
    assert done.stderr.count("\n") == 1


def test_import_bila_sim_imports_no_ray():
    code = "import sys, bila_sim, bila_sim.data.generate, bila_sim.cli; print('ray' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


@pytest.mark.parametrize("gpu, visible, device", [
    ("3", "3", "3"),  # Ray's GPU ids are CUDA ids: MuJoCo maps one listed in CUDA_VISIBLE_DEVICES to its EGL device
    (0, "0", "0"),
    ("GPU-5d8e", "GPU-1a2b,GPU-5d8e", "1"),  # a UUID: its position in CUDA_VISIBLE_DEVICES
    ("MIG-7", None, "0"),
])
def test_an_actor_renders_on_the_gpu_ray_gave_it(gpu, visible, device):
    assert ray_backend.egl_device_id(gpu, visible) == device


def test_actors_one_per_cpu_spread_over_nodes_with_an_even_share_of_each_gpu():
    nodes = [{"NodeID": "cpu", "Alive": True, "Resources": {"CPU": 4.0}},
             {"NodeID": "gpu", "Alive": True, "Resources": {"CPU": 7.0, "GPU": 3.0}},
             {"NodeID": "dead", "Alive": False, "Resources": {"CPU": 64.0}}]
    plan = ray_backend.plan_actors(nodes, None)
    assert len(plan) == 11 and {p.node for p in plan} == {"cpu", "gpu"}
    assert {p.gpus for p in plan if p.node == "gpu"} == {0.3333} and {p.gpus for p in plan if p.node == "cpu"} == {0}
    assert 7 * 0.3333 <= 3 and 3 * 0.3333 <= 1  # seven actors fit on three GPUs, three on each at most
    assert [p.node for p in ray_backend.plan_actors(nodes, 3)] == ["cpu", "gpu", "cpu"]
    assert ray_backend.gpu_share(2, 8) == 1.0 and ray_backend.gpu_share(16, 0) == 0.0


def test_ray_missing_is_one_line_of_advice(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r"pip install -e '\.\[ray\]'"):
        ray_cluster.import_ray()
