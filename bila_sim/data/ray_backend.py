"""Ray actors that make shards (``bila-sim generate --ray [ADDRESS]``).

Only `bila_sim.data.generate` uses this module, and only with ``--ray``, on a
Ray connected through `bila_sim.data.ray_cluster` (``import bila_sim`` never
imports ray). It knows nothing of datasets: `ActorPool.run` calls a picklable function ``make(job, workdir,
tick)`` for each job on an actor and yields what it returns.

Choices, and why:

- **One actor per CPU, each holding one GL context for its lifetime.** An
  actor is a long-lived process, so the GL context (created in ``__init__``,
  which also proves that rendering works on that node before any work is sent)
  and mujoco's import cost are paid once, as in the local pool. Actors are
  planned per node (`plan_actors`): ``CPU`` actors on each node, pinned to it
  softly (a dead node's actors restart elsewhere).
- **GPUs.** On a node with GPUs each actor asks for a share of one GPU,
  ``1 / ceil(CPUs / GPUs)``, so every GPU of the node gets the same number of
  actors and none is left out (Ray packs fractional requests onto one GPU
  until it is full). Before the first render the actor sets
  ``MUJOCO_EGL_DEVICE_ID`` from the GPU Ray assigned it (`egl_device_id`).
- **Environment before mujoco.** ``MUJOCO_GL`` is read when mujoco is first
  imported. The actor classes are sent by value (`_actor_classes`), so a Ray
  worker unpickles them without importing bila_sim; the actor's ``__init__``
  sets ``MUJOCO_GL`` (the driver's ``egl`` or ``osmesa``, else ``egl``),
  ``LP_NUM_THREADS=1`` (one llvmpipe thread per CPU) and ``OMP_NUM_THREADS=1``
  (one torch thread for a CAM attention provider) and only then imports
  bila_sim. Whatever environment a cluster's nodes were started with, the
  actors render the same way, and they can start in Ray's idle workers (a
  ``runtime_env`` would cost a new process each).
- **No shared filesystem needed.** ``make`` runs in a private folder of the
  actor on its own node (``/dev/shm`` where there is one) and returns bytes;
  the driver writes them into the output folder. The bytes are small (a shard
  of 64 episodes is ~2.5 MB).
- **Faults.** Actors restart when their process dies (``max_restarts``) and
  the task running on it is retried (``max_task_retries``), so a killed
  worker's job is redone from its start; jobs are deterministic, so the
  result is the same. Should an actor die for good (a node lost, restarts
  spent), its job goes back in the queue for another actor, at most
  `JOB_TRIES` times in all. An exception raised by ``make`` itself is not
  retried: it is re-raised in the driver, as the local pool does.
- **Progress.** ``tick(n)`` (n items of the job done) reaches a small
  progress actor; the driver polls it. A retried job reports from 0 again, so
  the progress actor keeps the maximum per job: the count never goes back or
  double-counts.
- **Same code everywhere.** Each actor reports `fingerprint` (package
  versions); an actor whose versions differ from the driver's is refused,
  since it would make other bytes under the driver's provenance.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from bila_sim.errors import BilaError, ConfigError

JOB_TRIES = 3
"""How many actors a job may be given (each retries it `MAX_TASK_RETRIES` times on restarts) before the run fails."""
MAX_RESTARTS = 4
MAX_TASK_RETRIES = 2
POLL_SECONDS = 0.2
WORKDIR_PREFIX = "bila-ray-"
"""The actors' private folders: ``bila-ray-PID-*`` in /dev/shm (or the temporary folder)."""
WORKER_ENV = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def worker_env() -> dict[str, str]:
    """The environment every actor starts with (before it imports mujoco)."""
    backend = os.environ.get("MUJOCO_GL", "egl")
    return {"MUJOCO_GL": backend if backend in ("egl", "osmesa") else "egl", **WORKER_ENV}


def egl_device_id(gpu_id: str | int, cuda_visible_devices: str | None) -> str:
    """``MUJOCO_EGL_DEVICE_ID`` for an actor that Ray gave the GPU ``gpu_id`` (an entry of the node's
    ``CUDA_VISIBLE_DEVICES``; Ray sets the actor's ``CUDA_VISIBLE_DEVICES`` to it).

    A numeric id is the GPU's CUDA id: MuJoCo's EGL backend (3.3 and later) finds the EGL device of a
    CUDA id that ``CUDA_VISIBLE_DEVICES`` lists (through ``EGL_NV_device_cuda``), and without that
    extension it indexes EGL's own device list, which on an NVIDIA node is the same order. An id
    that is not a number (a UUID, a MIG instance) is mapped through ``CUDA_VISIBLE_DEVICES`` to its
    position there, the index MuJoCo takes as "the n-th visible device"."""
    text = str(gpu_id).strip()
    if text.isdigit():
        return text
    visible = [d.strip() for d in (cuda_visible_devices or "").split(",") if d.strip()]
    return str(visible.index(text)) if text in visible else "0"


def gpu_share(cpus: int, gpus: float) -> float:
    """The GPU fraction each of a node's ``cpus`` actors asks for, 0 on a node without GPUs: every GPU
    gets ``ceil(cpus / gpus)`` actors at most, and Ray's 1e-4 resource grain never overfills one."""
    if gpus < 1 or cpus < 1:
        return 0.0
    per_gpu = math.ceil(cpus / int(gpus))
    return math.floor(10_000 / per_gpu) / 10_000


@dataclass(frozen=True)
class ActorPlan:
    node: str  # Ray node id
    gpus: float  # GPU share


def plan_actors(nodes: list[dict], limit: int | None) -> list[ActorPlan]:
    """One actor per CPU of every alive node (``ray.nodes()`` rows), at most ``limit``, spread over the
    nodes in turn so that a small run still uses every node."""
    slots = []
    for node in nodes:
        if not node.get("Alive", node.get("alive", False)):
            continue
        resources = node.get("Resources", {})
        cpus = int(resources.get("CPU", 0))
        share = gpu_share(cpus, resources.get("GPU", 0))
        slots.append([ActorPlan(node["NodeID"], share)] * cpus)
    plan = []
    while any(slots) and (limit is None or len(plan) < limit):
        for node_slots in slots:
            if node_slots and (limit is None or len(plan) < limit):
                plan.append(node_slots.pop())
    return plan


def _clean_stale_workdirs(root: Path) -> None:
    """Remove the private folders of actors whose process is gone (killed, so they could not)."""
    for path in root.glob(f"{WORKDIR_PREFIX}*"):
        try:
            pid = int(path.name[len(WORKDIR_PREFIX):].split("-")[0])
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(path, ignore_errors=True)
        except (ValueError, PermissionError):
            continue


class WorkerState:
    """What a `ShardWorker` actor holds (created in its ``__init__``, once the environment is set): its
    GL context, its private folder and what it reports about itself."""

    def __init__(self, gpus: list) -> None:
        if gpus:
            os.environ["MUJOCO_EGL_DEVICE_ID"] = egl_device_id(gpus[0], os.environ.get("CUDA_VISIBLE_DEVICES"))
        self.info = {"pid": os.getpid(), "host": socket.gethostname(), "gpus": [str(g) for g in gpus],
                     "egl_device": os.environ.get("MUJOCO_EGL_DEVICE_ID"), "error": None}
        root = Path("/dev/shm") if os.access("/dev/shm", os.W_OK) else Path(tempfile.gettempdir())
        _clean_stale_workdirs(root)
        self.workdir = Path(tempfile.mkdtemp(prefix=f"{WORKDIR_PREFIX}{os.getpid()}-", dir=root))
        try:
            from bila_sim.world import render

            render.gl_context()  # now, so that a node that cannot render says so before it is given work
        except BilaError as error:  # reported by ready(): a constructor that raises would only say "actor died"
            self.info["error"] = error

    def ready(self, fingerprint: Callable[[], dict] | None) -> dict:
        return {**self.info, "fingerprint": fingerprint() if fingerprint else None}

    def run(self, make: Callable, job, key: int, progress) -> tuple[int, object]:
        def tick(done: int) -> None:
            if progress is not None:
                progress.report.remote(key, done)

        return os.getpid(), make(job, self.workdir, tick)

    def close(self) -> None:
        shutil.rmtree(self.workdir, ignore_errors=True)


def _actor_classes() -> tuple[type, type]:
    """The two actor classes, `ShardWorker` and `Progress`, made here so that cloudpickle sends them by
    value: their bodies refer to nothing of bila_sim, so a Ray worker unpickles them without importing
    bila_sim (and with it mujoco, whose GL backend is fixed at import). `ShardWorker.__init__` first
    sets the environment it is given (``MUJOCO_GL``, ``LP_NUM_THREADS``, ``OMP_NUM_THREADS``), then
    imports bila_sim. A ``runtime_env`` would do the same, but Ray starts a new worker process for
    every new runtime environment (~1 s each); this way an actor can take one of Ray's idle ones. Its
    arguments are plain data (the ``make`` function and the fingerprint come with later calls)."""

    class ShardWorker:
        """One process, one GL context, a private folder; runs ``make`` jobs one at a time."""

        def __init__(self, env: dict[str, str]) -> None:
            import os

            os.environ.update(env)  # before anything imports mujoco
            import ray

            from bila_sim.data.ray_backend import WorkerState

            self.state = WorkerState(ray.get_gpu_ids())

        def ready(self, fingerprint):
            return self.state.ready(fingerprint)

        def run(self, make, job, key, progress):
            return self.state.run(make, job, key, progress)

        def close(self):
            self.state.close()

    class Progress:
        """Adds up the items done: the largest count reported per job (a retried job reports from 0)."""

        def __init__(self) -> None:
            self.done: dict[int, int] = {}

        def report(self, key: int, done: int) -> None:
            self.done[key] = max(self.done.get(key, 0), done)

        def total(self) -> int:
            return sum(self.done.values())

    return ShardWorker, Progress


@dataclass
class PoolReport:
    """What the pool did, for the run's summary."""

    actors: int = 0
    nodes: int = 0
    gpus: int = 0
    restarts: int = 0  # actor processes that died and came back (their job retried on them)
    requeued: int = 0  # jobs given to another actor after theirs died for good

    def line(self) -> str:
        return (f"ray: {self.actors} actors on {self.nodes} node(s)" + (f", {self.gpus} GPU(s)" if self.gpus else "")
                + f"; {self.restarts} worker restart(s), {self.requeued} job(s) moved to another actor")


class ActorPool:
    """`ShardWorker` actors on a connected Ray; `run` them over jobs. Use as a context manager."""

    def __init__(self, ray, limit: int | None, fingerprint: Callable[[], dict] | None = None) -> None:
        self.ray, self.fingerprint = ray, fingerprint
        self.expected = fingerprint() if fingerprint else None
        self.plan = plan_actors(ray.nodes(), limit)
        if not self.plan:
            raise ConfigError("the Ray cluster has no alive node with a CPU")
        self.report = PoolReport(nodes=len({p.node for p in self.plan}))
        self.worker_class, progress = _actor_classes()
        self.progress = ray.remote(progress).options(num_cpus=0).remote()
        self.starting: dict = {}  # ready() ref -> actor
        self.actors: dict = {}  # actor -> its plan
        self.pids: dict = {}  # actor -> its process id now
        self.gpus_seen: set[tuple[str, str]] = set()
        self.errors: list[BaseException] = []
        for plan in self.plan:
            self._start(plan)

    def _start(self, plan: ActorPlan) -> None:
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        actor = self.ray.remote(self.worker_class).options(
            num_cpus=1, num_gpus=plan.gpus or None, max_restarts=MAX_RESTARTS, max_task_retries=MAX_TASK_RETRIES,
            scheduling_strategy=NodeAffinitySchedulingStrategy(plan.node, soft=True)).remote(worker_env())
        self.starting[actor.ready.remote(self.fingerprint)] = actor
        self.actors[actor] = plan

    def __enter__(self) -> ActorPool:
        return self

    def __exit__(self, *exc) -> None:
        # Let each live actor remove its folder, then end them all (and stop them restarting).
        closing = [actor.close.remote() for actor in self.pids]
        if closing:
            self.ray.wait(closing, num_returns=len(closing), timeout=5)
        for actor in [*self.actors, self.progress]:
            self.ray.kill(actor, no_restart=True)

    def _ready(self, ref, actor) -> bool:
        try:
            info = self.ray.get(ref)
        except self.ray.exceptions.RayActorError as error:
            self.errors.append(error)
            return False
        if info["error"] is not None:
            raise BilaError(f"Ray node {info['host']}: {info['error']}")
        expected = self.expected
        if expected is not None and info["fingerprint"] != expected:
            raise ConfigError(f"Ray node {info['host']} runs other package versions ({info['fingerprint']}) than "
                              f"this machine ({expected}); install the same bila and dependencies on every node")
        self.pids[actor] = info["pid"]
        self.report.actors += 1
        self.gpus_seen |= {(info["host"], g) for g in info["gpus"]}
        self.report.gpus = len(self.gpus_seen)
        return True

    def done(self) -> int:
        """Items reported done so far over every job (the progress actor's count)."""
        return self.ray.get(self.progress.total.remote())

    def run(self, make: Callable, jobs: list, on_progress: Callable[[int], None] | None = None
            ) -> Iterator[tuple[object, object]]:
        """Yield ``(job, make(job, workdir, tick))`` as each job finishes, in any order."""
        ray = self.ray
        queue = deque((key, job, 0) for key, job in enumerate(jobs))
        idle, running = [], {}  # running: task ref -> (actor, key, job, tries)
        last_poll, waited = time.monotonic(), time.monotonic()
        while queue or running:
            while idle and queue:
                actor = idle.pop()
                key, job, tries = queue.popleft()
                running[actor.run.remote(make, job, key, self.progress)] = (actor, key, job, tries)
            if not running and not self.starting:
                error = self.errors[-1] if self.errors else None
                raise BilaError(f"every Ray actor died or could not start (last error: {error})") from error
            done, _ = ray.wait([*self.starting, *running], num_returns=1, timeout=POLL_SECONDS)
            for ref in done:
                if ref in self.starting:
                    actor = self.starting.pop(ref)
                    if self._ready(ref, actor):
                        idle.append(actor)
                    continue
                actor, key, job, tries = running.pop(ref)
                try:
                    pid, result = ray.get(ref)
                except ray.exceptions.RayTaskError as error:  # make() raised: as the local pool, raise it here
                    raise error.cause if isinstance(error.cause, BaseException) else error from None
                except ray.exceptions.RayActorError as error:  # the actor is gone for good
                    if tries + 1 >= JOB_TRIES:
                        raise BilaError(f"job {key} failed {JOB_TRIES} times: its Ray actor died each time "
                                        f"({error})") from None
                    self.report.requeued += 1
                    queue.appendleft((key, job, tries + 1))
                    plan = self.actors.pop(actor)
                    if self.pids.pop(actor, None) is not None:
                        self.report.actors -= 1  # counted again when its replacement is ready
                    ray.kill(actor, no_restart=True)
                    self._start(plan)  # a fresh actor in its place (scheduled softly: on another node if need be)
                    continue
                if pid != self.pids.get(actor):
                    self.report.restarts += 1
                    self.pids[actor] = pid
                idle.append(actor)
                yield job, result
            now = time.monotonic()
            if on_progress is not None and now - last_poll >= POLL_SECONDS:
                on_progress(self.done())
                last_poll = now
            if not self.report.actors and now - waited > 60:
                from tqdm import tqdm

                tqdm.write("waiting for Ray to start actors (is the cluster busy?)")
                waited = now
