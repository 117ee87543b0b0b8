"""The results table: paired tests, aggregation over seeds, the written table; one slow end-to-end run."""

import json
import multiprocessing
import os
import signal
import time

import numpy as np
import pytest

from bila_model.experiments import table
from bila_sim.errors import ConfigError


def test_paired_bootstrap_finds_a_real_difference_and_not_a_null_one():
    rng = np.random.default_rng(0)
    b = rng.random(400)
    better = b + 0.1 + 0.05 * rng.standard_normal(400)
    mean, low, high, p = table.paired_bootstrap(better, b, np.random.default_rng(1))
    assert low < 0.1 < high and mean == pytest.approx(0.1, abs=0.01) and p < 0.001
    _, low, high, p = table.paired_bootstrap(b, b, np.random.default_rng(1))
    assert low == high == 0.0 and p == 1.0
    assert table.wilcoxon(better, b) < 1e-6 and table.wilcoxon(b, b) == 1.0


def _results(seeds, episodes, shift):
    """Fake evaluations: every method's per-episode CIDEr-D is a base score plus its ``shift``."""
    rng = np.random.default_rng(0)
    base = rng.random(len(episodes))
    out = {}
    for method in table.METHODS:
        for seed in seeds:
            scores = base + shift[method] + 0.01 * rng.standard_normal(len(episodes))
            corpus = {k: 50.0 + 10 * shift[method] + seed for k in table.METRICS}
            corpus["CIDEr-D"] = 100 * float(scores.mean())
            out[method, seed] = {**corpus, "per_item": {"CIDEr-D": dict(zip(episodes, scores.tolist(), strict=True))}}
    return out


def test_the_table_aggregates_seeds_and_tests_the_full_model_against_each_method(tmp_path):
    spec = table.TableSpec("data", "cam", str(tmp_path / "runs"), str(tmp_path / "results"), seeds=(0, 1, 2))
    shift = {"nnfcm": 0.2, "nnfcm-no-nncm": 0.2, "nnfcm-no-cam": 0.15, "rfcm": 0.0, "sat": -0.1}
    episodes = [str(k) for k in range(200)]
    summary = table.aggregate(spec, _results(spec.seeds, episodes, shift))
    assert summary["episodes"] == 200
    bleu = summary["methods"]["rfcm"]["BLEU-4"]
    assert bleu["mean"] == pytest.approx(51.0) and bleu["std"] == pytest.approx(1.0)  # seeds add 0, 1, 2
    assert summary["tests"]["sat"]["mean_difference"] == pytest.approx(30.0, abs=0.5)
    assert summary["tests"]["sat"]["p_bootstrap"] < 0.001 and summary["tests"]["rfcm"]["p_wilcoxon"] < 1e-6
    assert summary["tests"]["nnfcm-no-nncm"]["p_bootstrap"] > 0.01  # no real difference
    chosen = {"knn": {"lam": 0.25, "temperature": 10.0, "k": 64}, "beam": dict.fromkeys(table.METHODS, 1),
              "grid": {"lam": [0.25], "temperature": [10.0], "beam": [1], "k": [64]}}
    path = table.write_table(spec, summary, chosen, {"train_hours": 1.0, "test_hours": 0.5})
    text = path.read_text(encoding="utf-8")
    assert all(f"| {table.LABELS[m]} |" in text for m in table.METHODS)
    assert "3 seeds" in text and "lambda 0.25" in text and 'make table SEEDS="0 1 2"' in text
    assert "training 1.0 h, test decoding 0.5 h" in text
    saved = json.loads((tmp_path / "results" / "table1.json").read_text(encoding="utf-8"))
    assert saved["methods"] == summary["methods"] and saved["meta"]["seeds"] == [0, 1, 2]


def test_bad_table_specs_are_refused():
    with pytest.raises(ConfigError, match="distinct"):
        table.TableSpec("d", "c", "r", "o", seeds=(0, 0))
    with pytest.raises(ConfigError, match="positive"):
        table.TableSpec("d", "c", "r", "o", jobs=0)


def test_a_terminated_table_stops_its_workers():
    """SIGTERM reaches only the table's own process; its training workers must not live on."""
    spec = table.TableSpec("d", "c", "r", "o", jobs=2)
    with pytest.raises(KeyboardInterrupt), table._pool(spec) as pool:
        for _ in range(spec.jobs):
            pool.submit(time.sleep, 30)
        while len(multiprocessing.active_children()) < spec.jobs:
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(30)  # the handler interrupts this sleep
    assert not multiprocessing.active_children()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


@pytest.mark.slow
def test_make_table_end_to_end_on_a_tiny_dataset(tiny_data, tiny_cam, tmp_path):
    """Every stage for real on the session's 24 episodes and CAM (tests/conftest.py): train 4 methods x 2 seeds,
    sweep on val, test, table, figures."""
    spec = table.TableSpec(str(tiny_data), str(tiny_cam), str(tmp_path / "runs"), str(tmp_path / "results"),
                           seeds=(0, 1), epochs=1, jobs=2)
    path = table.make_table(spec)
    assert "NNFCM (full)" in path.read_text(encoding="utf-8")
    results = tmp_path / "results"
    assert (results / "sweep.json").exists() and (results / "error_analysis.md").exists()
    assert list((results / "figures").glob("episode-*.png"))
    before = path.read_text(encoding="utf-8")
    table.make_table(spec)  # everything cached: the same table, run times included
    assert path.read_text(encoding="utf-8") == before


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
