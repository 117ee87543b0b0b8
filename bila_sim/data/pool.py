"""The local process pool that makes shards (`bila_sim.data.generate`) and futures files
(`bila_sim.data.futures`): one process per core, whole jobs each, progress from every worker.

A job's function runs in a worker and reports progress by calling `tick` (one item done);
`run_local` yields each job's result in this process as the job finishes, re-raising a
worker's exception here. Which worker ran a job never changes what it makes.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import sys
from collections.abc import Callable, Iterator

from tqdm import tqdm

from bila_sim.world import render

_PROGRESS: mp.Queue | None = None


def _init_worker(progress: mp.Queue) -> None:
    global _PROGRESS
    _PROGRESS = progress
    # One worker per core: one llvmpipe thread, and one torch thread for a CAM attention provider
    # (torch reads OMP_NUM_THREADS when it is first imported, which happens in the worker).
    os.environ.setdefault("LP_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def tick(done: int) -> None:
    """Report one more item done (in a pool worker; nothing elsewhere)."""
    if _PROGRESS is not None:
        _PROGRESS.put(1)


def run_local(run: Callable, jobs: list, workers: int, items: int, progress: bool, unit: str,
              postfix: Callable[[], dict] | None = None) -> Iterator[object]:
    """Yield ``run(job)`` for every job, made by ``workers`` processes, as each finishes; a bar of
    ``items`` ``unit`` s, with ``postfix()`` beside it."""
    if not jobs:
        return
    # Fork starts workers fastest, but a child forked after this process rendered (a notebook that
    # previewed a scene) inherits a GL context it cannot use and hangs in EGL: spawn then.
    fork = sys.platform.startswith("linux") and not render.has_gl_context()
    context = mp.get_context("fork" if fork else "spawn")
    ticks = context.Queue()
    bar = tqdm(total=items, unit=unit, disable=not progress, smoothing=0.05)
    with context.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(ticks,)) as pool:
        pending = [pool.apply_async(run, (job,)) for job in jobs]
        while pending:
            try:
                bar.update(ticks.get(timeout=0.2))
            except queue.Empty:
                pass
            for result in [r for r in pending if r.ready()]:
                pending.remove(result)
                yield result.get()  # re-raises a worker's exception here
            if postfix is not None:
                bar.set_postfix(**postfix(), refresh=False)
        while not ticks.empty():
            bar.update(ticks.get())
    bar.close()
