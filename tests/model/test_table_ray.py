"""``bila-model table --ray``: the table's jobs as Ray tasks, on a real local Ray instance of 2 CPUs."""

import os
import signal
import time

import pytest

pytest.importorskip("ray", reason="needs bila[ray]")

from bila_model.experiments import jobs, table, table_spec  # noqa: E402


def test_the_ray_path_runs_the_same_job_functions_and_hands_back_their_results_and_errors(tmp_path):
    run = tmp_path / "runs" / "nnfcm-seed0"
    run.mkdir(parents=True)
    (run / "best.pt").write_bytes(b"weights")
    missing = table_spec.TableSpec(str(tmp_path / "no-data"), str(tmp_path / "runs"), str(tmp_path / "out"), seeds=(0,),
                                   epochs=1, ray="local")
    nnfcm = table_spec.KINDS["nnfcm"]  # its CAM run is missing
    with pytest.raises(Exception) as local:  # noqa: PT011 - whatever the job raises, the Ray path must raise it too
        table._train_job(missing, nnfcm, 0)
    with jobs.job_pool(missing.jobs, missing.ray) as pool:
        assert isinstance(pool, jobs.RayJobs) and pool.resources == {"num_cpus": 1}
        assert jobs.slots(pool, missing.jobs) == missing.jobs  # the local instance's CPUs
        pid = pool.submit(os.getpid)
        weights = pool.submit(table.weights_id, run)
        failed = pool.submit(table._train_job, missing, nnfcm, 0)
        assert pid.result(timeout=120) != os.getpid()  # another process: a Ray worker
        assert weights.result(timeout=120) == table.weights_id(run)
        with pytest.raises(type(local.value)) as remote:
            failed.result(timeout=120)
    assert str(remote.value) == str(local.value)
    import ray

    assert not ray.is_initialized()  # the local instance it started is shut down


def test_a_terminated_table_cancels_its_ray_tasks():
    """On a cluster this process joined (here: a local instance it started itself, which the table leaves
    running), SIGTERM stops the table and cancels its tasks rather than leaving them to train on."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        spec = table_spec.TableSpec("d", "r", "o", jobs=2, ray="auto")
        handler = signal.getsignal(signal.SIGTERM)  # Ray's own
        with pytest.raises(KeyboardInterrupt), jobs.job_pool(spec.jobs, spec.ray) as pool:
            futures = [pool.submit(time.sleep, 60) for _ in range(2)]
            time.sleep(2)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(60)  # the handler interrupts this sleep
        assert signal.getsignal(signal.SIGTERM) is handler
        for future in futures:
            with pytest.raises(ray.exceptions.TaskCancelledError):
                future.result(timeout=30)
        assert ray.is_initialized()  # not the table's to shut down
    finally:
        ray.shutdown()


@pytest.mark.slow
def test_make_table_on_ray_end_to_end_then_cached_for_the_local_pool(tiny_data, tmp_path, monkeypatch):
    """Every stage for real on the session's tiny dataset (the main rows), the training jobs (CAMs, then the
    captioners that read them) and test jobs as Ray tasks; then the local pool finds every run and test
    result cached and writes the same table."""
    for name, grid in {"SWEEP_LAMBDA": (0.25,), "SWEEP_TEMPERATURE": (10.0,), "SWEEP_K": (16, 64)}.items():
        monkeypatch.setattr(table, name, grid)  # a smaller sweep: test_table.py's end-to-end test sweeps the grid
    spec = table_spec.TableSpec(str(tiny_data), str(tmp_path / "runs"), str(tmp_path / "results"), seeds=(0,), epochs=1,
                                jobs=2, ray="local", generalisation_seeds=0)
    path = table.make_table(spec)
    before = path.read_text(encoding="utf-8")
    assert "NNFCM (full)" in before and "NNFCM (paper CAM)" in before
    local = table_spec.TableSpec(spec.data, spec.runs, spec.out, seeds=(0,), epochs=1, jobs=2, generalisation_seeds=0)
    assert table.make_table(local).read_text(encoding="utf-8") == before
