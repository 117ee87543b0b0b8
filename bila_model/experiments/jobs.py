"""The table's job pool: one-thread worker processes, or Ray tasks across a cluster, behind one interface.

Both hand out a `Future` per job (`ProcessPoolExecutor.submit`'s interface), so the table's stages are
the same code for both. Ctrl-C reaches the whole process group, but SIGTERM (``kill``, a cluster
scheduler's time limit) reaches only this process: inside `job_pool` it is turned into the same
interrupt, and the running jobs are stopped rather than left to train on as orphans (their runs resume
from the last finished epoch).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

from bila_sim.data import connect_ray


def one_thread() -> None:
    """A job's process trains with one torch thread (on a small CPU two one-thread jobs train ~1.5x
    faster than one two-thread job)."""
    import torch

    torch.set_num_threads(1)


def _interrupt(signum: int, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """SIGTERM raises `KeyboardInterrupt` in the main thread while inside; the previous handler after."""
    in_main = threading.current_thread() is threading.main_thread()  # signal handlers live only there
    previous = signal.signal(signal.SIGTERM, _interrupt) if in_main else None
    try:
        yield
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _ray_job(fn, *args):
    """A job in a Ray worker: one torch thread, as in the local pool."""
    one_thread()
    return fn(*args)


class RayJobs:
    """Jobs as Ray tasks, behind `ProcessPoolExecutor.submit`'s interface (a `Future` per job). Each task
    asks for one GPU when the cluster has GPUs, else for one CPU (``slots``: as many jobs as the cluster
    has of them run at once); Ray retries a task whose worker died, and the job resumes its run from the
    last finished epoch. A job reads and writes at the paths it is given on every node: a cluster needs
    them absolute and on shared storage."""

    def __init__(self, ray) -> None:
        self.ray, self.refs = ray, []
        resources = ray.cluster_resources()
        gpus = resources.get("GPU", 0) >= 1
        self.resources = {"num_gpus": 1} if gpus else {"num_cpus": 1}
        self.slots = max(1, int(resources.get("GPU" if gpus else "CPU", 1)))
        self.task = ray.remote(_ray_job).options(**self.resources, max_retries=2,
                                                 runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})

    def submit(self, fn: Callable, *args) -> Future:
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


Pool = ProcessPoolExecutor | RayJobs


@contextmanager
def job_pool(jobs: int, ray: str | None = None) -> Iterator[Pool]:
    """``jobs`` one-thread worker processes that stop with the caller; with ``ray`` (an address, or
    ``"local"``), `RayJobs` on that Ray instead."""
    if ray is not None:
        with _ray_pool(ray, jobs) as pool:
            yield pool
        return
    pool = ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), initializer=one_thread)
    with sigterm_interrupts():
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


def slots(pool: Pool, jobs: int) -> int:
    """How many jobs run at once: the local pool's ``jobs`` processes, or what the Ray cluster has room for."""
    return pool.slots if isinstance(pool, RayJobs) else jobs


@contextmanager
def _ray_pool(address: str, jobs: int) -> Iterator[RayJobs]:
    """`RayJobs` on the Ray this process is connected to, else on ``address`` (a new local instance of
    ``jobs`` CPUs for ``"local"``, shut down on leaving); cancelled (their workers killed) if the caller
    stops early."""
    with connect_ray(address, jobs) as ray:
        pool = RayJobs(ray)
        with sigterm_interrupts():
            try:
                yield pool
            except BaseException:
                pool.cancel()
                raise
