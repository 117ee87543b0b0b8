"""The results table: what it trains and in which order, the paired and seed-level tests, aggregation over
seeds, the written table; two slow end-to-end runs on the tiny dataset."""

import json
import multiprocessing
import os
import signal
import subprocess
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pytest

from bila_model.experiments import jobs, stats, table, table_markdown, table_spec
from bila_sim.data import Metrics
from bila_sim.data.schema import FORMAT, MANIFEST, SCHEMA_VERSION, SPLITS
from bila_sim.errors import ConfigError

CHOSEN = {"knn": {"lam": 0.25, "temperature": 10.0, "k": 64}, "beam": {r.name: 1 for r in table_spec.MAIN_ROWS},
          "grid": {"lam": [0.25], "temperature": [10.0], "beam": [1], "k": [64]},
          "selected_on": "all 474 caption/val episodes, seed 0's runs, CIDEr-D"}
TIMING = {"train_hours": {"cam": 0.5, "nnfcm": 1.0}, "test_hours": 0.5, "stage_hours": {"train": 1.25, "sweep": 2.0}}


def test_paired_bootstrap_finds_a_real_difference_and_not_a_null_one():
    rng = np.random.default_rng(0)
    b = rng.random(400)
    better = b + 0.1 + 0.05 * rng.standard_normal(400)
    mean, low, high, p = stats.paired_bootstrap(better, b, np.random.default_rng(1))
    assert low < 0.1 < high and mean == pytest.approx(0.1, abs=0.01) and p < 0.001
    _, low, high, p = stats.paired_bootstrap(b, b, np.random.default_rng(1))
    assert low == high == 0.0 and p == 1.0
    assert stats.wilcoxon(better, b) < 1e-6 and stats.wilcoxon(b, b) == 1.0


def test_the_seed_level_test_weighs_a_difference_against_how_much_the_seeds_vary():
    seeds = np.array([50.0, 53.0, 49.0, 55.0, 51.0])
    assert stats.seed_ttest(seeds + 5 + np.array([0.1, -0.1, 0.2, 0.0, -0.2]), seeds) < 1e-4  # steady: significant
    assert stats.seed_ttest(seeds + np.array([3.0, -2.0, 1.0, -3.0, 2.0]), seeds) > 0.5  # as large, but noise
    assert np.isnan(stats.seed_ttest(seeds[:1] + 5, seeds[:1]))  # one seed: nothing to test
    assert np.isnan(stats.seed_ttest(seeds, seeds))


def _results(spec, episodes, shift):
    """Fake evaluations of every row x seed: per-episode CIDEr-D and obstacle F1 are a base score plus the
    row's ``shift``; the corpus scores are 50 + 10 x shift + seed (and some noise for the tested metrics)."""
    rng = np.random.default_rng(0)
    base = rng.random(len(episodes))
    out = {}
    for row in spec.rows:
        for seed in spec.seeds_for(row):
            scores = {k: base + shift[row.name] + 0.01 * rng.standard_normal(len(episodes)) for k in table_spec.TESTED}
            per_item = {k: dict(zip(map(int, episodes), v.tolist(), strict=True)) for k, v in scores.items()}
            corpus = {k: 50.0 + 10 * shift[row.name] + seed + 0.1 * (k in table_spec.TESTED) * rng.standard_normal()
                      for k in table_spec.METRICS}
            corpus["grounded_order"] = None  # no comparable pair: left out of the table
            out[row.name, seed] = Metrics({**corpus, "episodes": len(episodes)}, per_item)
    return out


SHIFT = {"nnfcm": 0.2, "nnfcm-no-nncm": 0.2, "nnfcm-no-cam": 0.15, "rfcm": 0.0, "sat": -0.1, "nnfcm-paper": 0.1,
         "nnfcm-unseen_room": 0.05, "nnfcm-unseen_objects": 0.0, "nnfcm-caption_mixed": 0.1}


def _references(spec):
    rows = {ref: {k: 10.0 + i for k in table_spec.METRICS} for i, ref in enumerate(table_spec.REFERENCES)}
    return {f"{p}/test": {"episodes": 200, "rows": rows} for p in ("caption", "caption_mixed")}


def _tests_of(text, metric):
    """The lines of the written tests' table on ``metric``, one per row tested against the full model."""
    return [line for line in text.splitlines() if line.startswith("| ") and line.split(" | ")[1:2] == [metric]]


def test_the_table_aggregates_seeds_and_tests_the_full_model_against_each_row(tmp_path):
    spec = table_spec.TableSpec("data", str(tmp_path / "runs"), str(tmp_path / "results"), seeds=(0, 1, 2),
                                generalisation_seeds=3)
    episodes = [str(k) for k in range(200)]
    summary = stats.aggregate(spec, _results(spec, episodes, SHIFT))
    assert summary["episodes"] == 200 and set(summary["methods"]) == {r.name for r in table_spec.MAIN_ROWS}
    bleu = summary["methods"]["rfcm"]["BLEU-4"]
    assert bleu["mean"] == pytest.approx(51.0) and bleu["std"] == pytest.approx(1.0)  # seeds add 0, 1, 2
    assert bleu["seeds"] == pytest.approx([50.0, 51.0, 52.0])
    assert "grounded_order" not in summary["methods"]["rfcm"]
    for metric in table_spec.TESTED:
        sat = summary["tests"]["sat"][metric]
        assert sat["mean_difference"] == pytest.approx(30.0, abs=0.5) and sat["p_bootstrap"] < 0.001
        assert summary["tests"]["rfcm"][metric]["p_wilcoxon"] < 1e-6
        assert summary["tests"]["nnfcm-no-nncm"][metric]["p_bootstrap"] > 0.01  # no real difference
        assert sat["p_seeds"] < 0.01 and summary["tests"]["nnfcm-no-nncm"][metric]["p_seeds"] > 0.01
    assert set(summary["tests"]) == {r.name for r in table_spec.MAIN_ROWS[1:]}
    room = summary["generalisation"]["nnfcm-unseen_room"]
    assert room["split"] == "unseen_room/test" and room["metrics"]["BLEU-4"]["mean"] == pytest.approx(51.5)
    summary["references"] = _references(spec)
    text = table_markdown.write_table(spec, summary, CHOSEN, TIMING).read_text(encoding="utf-8")
    assert all(f"| {row.label} |" in text for row in (*table_spec.MAIN_ROWS, *table_spec.GENERALISATION_ROWS))
    assert text.count("| reference: grammar oracle |") == 2  # beside the methods and beside the collision row
    assert "| NNFCM (paper CAM) | obstacle F1 |" in text and "p (seeds, paired t)" in text
    assert text.index("## The full model against") < text.index("## Generalisation") < text.index("## Decoding")
    assert "51.50 +- 1.00" in text
    assert len(_tests_of(text, "obstacle F1")) == len(table_spec.MAIN_ROWS) - 1
    assert not any(line.endswith("| n/a |") for line in _tests_of(text, "obstacle F1"))
    assert "3 seeds" in text and "lambda 0.25" in text and "all 474 caption/val episodes" in text
    assert "--seeds 0 1 2 --epochs 30 --generalisation-seeds 3" in text and "its first 3 seeds" in text
    assert "cam 0.50 h, nnfcm 1.00 h; test decoding 0.50 h. Wall time per stage: train 1.25 h, sweep 2.00 h" in text
    saved = json.loads((tmp_path / "results" / "table1.json").read_text(encoding="utf-8"))
    assert saved["methods"] == summary["methods"] and saved["meta"]["seeds"] == [0, 1, 2]
    assert saved["meta"]["generalisation_seeds"] == 3
    assert saved["meta"]["stage_hours"] == TIMING["stage_hours"]


def test_the_generalisation_rows_are_on_the_first_seed_unless_asked_for_more(tmp_path):
    spec = table_spec.TableSpec("data", str(tmp_path / "runs"), str(tmp_path / "results"), seeds=(0, 1, 2))
    todo = table.to_train(spec)
    assert [(k.name, s) for k, s in todo if k in table_spec.GENERALISATION_KINDS] == [
        (k.name, 0) for k in table_spec.GENERALISATION_KINDS]
    assert [(k.name, s) for k, s in todo if k in table_spec.MAIN_KINDS] == [
        (k.name, s) for s in (0, 1, 2) for k in table_spec.MAIN_KINDS]
    summary = stats.aggregate(spec, _results(spec, [str(k) for k in range(50)], SHIFT))
    room = summary["generalisation"]["nnfcm-unseen_room"]["metrics"]["BLEU-4"]
    assert room == {"mean": pytest.approx(50.5), "std": 0.0, "seeds": [pytest.approx(50.5)]}  # seed 0's alone
    summary["references"] = _references(spec)
    text = table_markdown.write_table(spec, summary, CHOSEN, TIMING).read_text(encoding="utf-8")
    general = text.split("## Generalisation")[1].split("## Decoding")[0]
    assert "its first seed only" in general and "| NNFCM, unseen room | unseen_room/test | 50 | 50.50 |" in general
    assert "| NNFCM (full) | caption/test | 50 | 53.00 +- 1.00 |" in general
    assert "--generalisation-seeds 1" in text


def test_one_seed_has_no_spread_and_no_seed_level_test_and_the_extra_rows_can_be_left_out(tmp_path):
    spec = table_spec.TableSpec("data", str(tmp_path / "runs"), str(tmp_path / "results"), seeds=(0,),
                                generalisation_seeds=0)
    summary = stats.aggregate(spec, _results(spec, [str(k) for k in range(50)], SHIFT))
    assert summary["generalisation"] == {} and summary["tests"]["sat"]["CIDEr-D"]["p_seeds"] is None
    summary["references"] = _references(spec)
    text = table_markdown.write_table(spec, summary, CHOSEN, TIMING).read_text(encoding="utf-8")
    assert "One seed" in text and " +- " not in text.split("## The full model")[0]
    assert "## Generalisation" not in text and "| NNFCM, unseen room |" not in text
    assert text.count("| reference: blind caption |") == 1 and "--generalisation-seeds 0" in text
    assert [k for k, _ in table.to_train(spec)] == list(table_spec.MAIN_KINDS)
    assert all(line.endswith("| n/a |") for line in _tests_of(text, "obstacle F1")) and _tests_of(text, "CIDEr-D")


def test_the_generalisation_rows_decode_as_the_full_model_was_chosen():
    chosen = {"beam": {**{r.name: 1 for r in table_spec.MAIN_ROWS}, "nnfcm": 3}}
    assert all(table._beam_for(r, chosen) == 3 for r in table_spec.GENERALISATION_ROWS)
    assert table._beam_for(table_spec.MAIN_ROWS[-1], chosen) == 1  # the paper-CAM row has its own


def test_every_captioner_reads_a_cam_of_the_same_table_and_the_pipeline_it_needs():
    from bila_sim.data import PIPELINES

    for kinds in (table_spec.MAIN_KINDS, (*table_spec.MAIN_KINDS, *table_spec.GENERALISATION_KINDS)):
        names = [k.name for k in kinds]
        for i, kind in enumerate(kinds):
            if isinstance(kind, table_spec.CaptionerKind) and kind.cam is not None:
                cam = table_spec.KINDS[kind.cam]
                assert names.index(kind.cam) < i and cam.split == PIPELINES[kind.pipeline]
    assert table_spec.KINDS["nnfcm-no-cam"].cam is None and table_spec.KINDS["cam-paper"].mode == "paper"
    assert table_spec.KINDS["nnfcm-paper"].cam == "cam-paper"


class _RecordingPool:
    """Stands in for the process pool: each training job sleeps in a thread, and the pool logs when it
    starts and ends (more threads than slots: only the scheduler holds jobs back)."""

    def __init__(self) -> None:
        self.log: list[tuple[str, str, int]] = []
        self.submitted: list[tuple[str, int]] = []
        self.threads = ThreadPoolExecutor(8)

    def submit(self, fn, spec, kind, seed) -> Future:
        assert fn is table._train_job
        self.submitted.append((kind.name, seed))

        def job() -> None:
            self.log.append(("start", kind.name, seed))
            time.sleep(0.02 if isinstance(kind, table_spec.CamKind) else 0.005)
            self.log.append(("end", kind.name, seed))

        return self.threads.submit(job)


def test_training_starts_each_seed_with_its_cam_and_a_captioner_once_its_cam_is_trained():
    spec = table_spec.TableSpec("d", "r", "o", seeds=(0, 1), jobs=2)
    done_cam = {("cam", 0), ("cam", 1)}  # as if finished before: not in the list
    todo = [(k, s) for s in spec.seeds for k in spec.kinds if (k.name, s) not in done_cam]
    pool = _RecordingPool()
    finished = list(table._train_in_order(pool, 2, spec, todo))
    assert sorted(finished, key=str) == sorted(todo, key=str)
    ends = [(name, seed) for event, name, seed in pool.log if event == "end"]
    assert pool.submitted[:2] == [("nnfcm", 0), ("nnfcm-no-cam", 0)]  # the first two of the list are ready
    for kind, seed in todo:
        if isinstance(kind, table_spec.CaptionerKind) and kind.cam is not None and (kind.cam, seed) not in done_cam:
            assert pool.log.index(("end", kind.cam, seed)) < pool.log.index(("start", kind.name, seed))
    running = np.cumsum([1 if event == "start" else -1 for event, _, _ in pool.log])
    assert running.max() <= 2 and len(ends) == len(todo)
    pool.threads.shutdown()


def test_a_failed_training_job_stops_the_table():
    class FailingPool:
        def submit(self, fn, spec, kind, seed) -> Future:
            future: Future = Future()
            future.set_exception(ConfigError(f"{kind.name} failed"))
            return future

    spec = table_spec.TableSpec("d", "r", "o", seeds=(0,))
    with pytest.raises(ConfigError, match="failed"):
        list(table._train_in_order(FailingPool(), 2, spec, [(k, 0) for k in spec.kinds]))


def _dataset_with_splits(path, splits):
    """A dataset folder holding only a manifest and ``splits``: what `check_splits` reads."""
    path.mkdir()
    (path / MANIFEST).write_text(json.dumps({"format": FORMAT, "schema_version": SCHEMA_VERSION}), encoding="utf-8")
    (path / SPLITS).write_text(json.dumps(splits), encoding="utf-8")
    return path


def test_a_dataset_without_episodes_for_a_row_is_refused_before_any_training(tmp_path):
    full = {s: {"train": [1], "val": [2], "test": [3]} for s in
            ("cam", "caption", "caption_mixed", "cam_unseen_room", "unseen_room", "cam_unseen_objects",
             "unseen_objects")}
    no_room = _dataset_with_splits(tmp_path / "no_room", {**full, "unseen_room": {**full["unseen_room"], "test": []}})
    with pytest.raises(ConfigError, match=r"no episodes in unseen_room/test: .*--generalisation-seeds 0"):
        table_spec.check_splits(table_spec.TableSpec(str(no_room), "r", "o"))
    table_spec.check_splits(table_spec.TableSpec(str(no_room), "r", "o", generalisation_seeds=0))
    no_test = _dataset_with_splits(tmp_path / "no_test", {**full, "caption": {**full["caption"], "test": []}})
    with pytest.raises(ConfigError, match=r"no episodes in caption/test: make a bigger dataset$"):
        table_spec.check_splits(table_spec.TableSpec(str(no_test), "r", "o"))
    table_spec.check_splits(table_spec.TableSpec(str(_dataset_with_splits(tmp_path / "full", full)), "r", "o"))


def test_a_finished_run_made_otherwise_is_refused_not_reported(tmp_path):
    spec = table_spec.TableSpec(str(tmp_path / "data"), str(tmp_path / "runs"), "o", epochs=3)
    cam = table_spec.KINDS["cam"]
    run = spec.run("cam", 0)
    run.mkdir(parents=True)
    (run / "history.json").write_text(json.dumps({"best_epoch": 2, "best_val": 0.5, "stopped": "reached 3 epochs",
                                                  "epochs": [{"seconds": 60.0}] * 3}), encoding="utf-8")
    (run / "config.json").write_text(json.dumps(table_spec.made_with(spec, cam, 0)), encoding="utf-8")
    assert table_spec.finished(spec, cam, 0) is None  # its test metrics are not written yet
    (run / "metrics.json").write_text("{}", encoding="utf-8")
    assert table_spec.finished(spec, cam, 0)["train_seconds"] == 180.0
    longer = table_spec.TableSpec(spec.data, spec.runs, "o", epochs=30)
    with pytest.raises(ConfigError, match=r"cam-seed0 was made with other settings \(train in its config.json\)"):
        table_spec.finished(longer, cam, 0)
    assert table_spec.finished(spec, table_spec.KINDS["nnfcm"], 0) is None  # never trained


def test_bad_table_specs_are_refused():
    with pytest.raises(ConfigError, match="distinct"):
        table_spec.TableSpec("d", "r", "o", seeds=(0, 0))
    with pytest.raises(ConfigError, match="positive"):
        table_spec.TableSpec("d", "r", "o", jobs=0)
    with pytest.raises(ConfigError, match=r"--generalisation-seeds must be between 0 and the 2 seeds, got 3"):
        table_spec.TableSpec("d", "r", "o", seeds=(0, 1), generalisation_seeds=3)


def test_a_terminated_table_stops_its_workers():
    """SIGTERM reaches only the table's own process; its training workers must not live on."""
    spec = table_spec.TableSpec("d", "r", "o", jobs=2)
    with pytest.raises(KeyboardInterrupt), jobs.job_pool(spec.jobs) as pool:
        for _ in range(spec.jobs):
            pool.submit(time.sleep, 30)
        while len(multiprocessing.active_children()) < spec.jobs:
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(30)  # the handler interrupts this sleep
    assert not multiprocessing.active_children()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_a_stage_at_work_adds_its_wall_time_even_when_interrupted(tmp_path):
    spec = table_spec.TableSpec("d", "r", str(tmp_path))
    with table._stage_clock(spec, "sweep"):
        time.sleep(0.01)
    with pytest.raises(KeyboardInterrupt), table._stage_clock(spec, "sweep"):
        raise KeyboardInterrupt
    seconds = json.loads((tmp_path / "stage-seconds.json").read_text(encoding="utf-8"))
    assert set(seconds) == {"sweep"} and seconds["sweep"] >= 0.01


def _small_sweep(monkeypatch):
    """A smaller grid for an end-to-end test that is about something else: the whole grid is swept in
    `test_make_table_end_to_end_on_a_tiny_dataset`, and most of a tiny table's time is the sweep."""
    for name, grid in {"SWEEP_LAMBDA": (0.25,), "SWEEP_TEMPERATURE": (10.0,), "SWEEP_K": (16, 64)}.items():
        monkeypatch.setattr(table, name, grid)


def _assert_runs_read_their_cams(spec):
    for kind, seed in ((k, s) for k in spec.kinds for s in spec.seeds_for(k)):
        config = json.loads((spec.run(kind.name, seed) / "config.json").read_text(encoding="utf-8"))
        if isinstance(kind, table_spec.CamKind):
            assert config["split"] == kind.split and config["cam"]["mode"] == kind.mode
        else:
            cam = None if kind.cam is None else str(spec.run(kind.cam, seed).resolve())
            assert config["cam_run"] == cam and config["pipeline"] == kind.pipeline


@pytest.mark.slow
def test_make_table_end_to_end_on_a_tiny_dataset(tiny_data, tmp_path):
    """Every stage for real on the session's 24 episodes (tests/conftest.py), the main rows only: a CAM of
    each mode and 5 captioners x 2 seeds, the sweep on val, test, base rates, table, figures."""
    spec = table_spec.TableSpec(str(tiny_data), str(tmp_path / "runs"), str(tmp_path / "results"), seeds=(0, 1),
                                epochs=1, jobs=2, generalisation_seeds=0)
    path = table.make_table(spec)
    text = path.read_text(encoding="utf-8")
    assert all(f"| {row.label} |" in text for row in table_spec.MAIN_ROWS) and "| reference: geometric rule |" in text
    assert "## Generalisation" not in text
    _assert_runs_read_their_cams(spec)
    results = tmp_path / "results"
    val = len(json.loads((tiny_data / "splits.json").read_text(encoding="utf-8"))["caption"]["val"])
    sweep = json.loads((results / "sweep.json").read_text(encoding="utf-8"))
    assert sweep["selected_on"].startswith(f"all {val} caption/val episodes") and set(sweep["beam"]) == {
        r.name for r in table_spec.MAIN_ROWS}
    saved = json.loads((results / "table1.json").read_text(encoding="utf-8"))
    assert set(saved["meta"]["train_hours"]) == {k.name for k in table_spec.MAIN_KINDS}
    assert {"train", "sweep", "test", "base rates", "diagnosis"} <= set(saved["meta"]["stage_hours"])
    assert (results / "error_analysis.md").exists() and list((results / "figures").glob("episode-*.png"))
    table.make_table(spec)  # everything cached: the same table, run times included
    assert path.read_text(encoding="utf-8") == text


@pytest.mark.slow
def test_make_table_with_the_generalisation_and_collision_rows_on_a_tiny_dataset(tiny_data, tmp_path, monkeypatch):
    """The tiny dataset holds episodes of the held-out room and obstacle types: with one seed, every run
    (CAMs of three CAM splits) and every row, on its own pipeline's test split."""
    _small_sweep(monkeypatch)
    spec = table_spec.TableSpec(str(tiny_data), str(tmp_path / "runs"), str(tmp_path / "results"), seeds=(0,),
                                epochs=1, jobs=2)
    text = table.make_table(spec).read_text(encoding="utf-8")
    assert all(f"| {row.label} |" in text for row in table_spec.GENERALISATION_ROWS)
    assert "| unseen_room/test |" in text and "caption_mixed/test" in text
    assert text.count("| reference: grammar oracle |") == 2
    _assert_runs_read_their_cams(spec)
    for row in table_spec.GENERALISATION_ROWS:
        metrics = json.loads((spec.run(row.trained, 0) / f"metrics-test-table-{row.name}.json").read_text(
            encoding="utf-8"))
        splits = json.loads((tiny_data / "splits.json").read_text(encoding="utf-8"))
        assert metrics["episodes"] == len(splits[row.pipeline]["test"])
    saved = json.loads((tmp_path / "results" / "table1.json").read_text(encoding="utf-8"))
    assert saved["tests"]["sat"]["grounded_obstacle_f1"]["p_seeds"] is None  # one seed


def test_a_cached_stage_made_with_other_settings_is_run_again(tmp_path):
    path = tmp_path / "sweep.json"
    assert table._cached(path, knn={"lam": 0.5}) is None
    path.write_text(json.dumps({"knn": {"lam": 0.5}, "beams": [1, 3]}), encoding="utf-8")
    assert table._cached(path, knn={"lam": 0.5}, beams=[1, 3]) == {"knn": {"lam": 0.5}, "beams": [1, 3]}
    assert table._cached(path, knn={"lam": 0.75}) is None
    assert table._cached(path, grid=[0.1]) is None  # made before the grid was recorded


def test_a_run_is_known_by_its_weights(tmp_path):
    (tmp_path / "best.pt").write_bytes(b"first weights")
    first = table.weights_id(tmp_path)
    assert table.weights_id(tmp_path) == first
    (tmp_path / "best.pt").write_bytes(b"retrained weights")
    assert table.weights_id(tmp_path) != first


def test_the_recorded_commit_is_dirty_when_code_changes_not_when_the_tables_output_does(tmp_path):
    def git(*args: str) -> None:
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True,
                       capture_output=True)

    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "sweep.json").write_text("{}\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-q", "-m", "first")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tmp_path, check=True, capture_output=True,
                          text=True).stdout.strip()
    assert table_markdown._commit(tmp_path / "results", tmp_path) == head
    (tmp_path / "results" / "sweep.json").write_text('{"rows": []}\n')  # the table's own cache moved on
    assert table_markdown._commit(tmp_path / "results", tmp_path) == head
    (tmp_path / "code.py").write_text("x = 2\n")
    assert table_markdown._commit(tmp_path / "results", tmp_path) == f"{head}-dirty"
    assert table_markdown._commit(tmp_path / "elsewhere", tmp_path / "results") == f"{head}-dirty"
    assert table_markdown._commit(tmp_path / "results", tmp_path.parent) == "unknown"  # not a checkout
