"""Early stopping's watched quantity (`TrainOptions.stop_on`) and `bila-model stopping`'s comparison."""

import pytest

from bila_model.evaluate import evaluate
from bila_model.experiments.stopping import compare_stopping, stopping_markdown
from bila_model.train import TrainOptions, train_cam, train_captioner
from bila_sim.errors import ConfigError


def test_runs_stopped_on_the_objective_and_on_the_ce_are_compared_on_val(tiny_data, tiny_cam, tmp_path):
    runs = []
    for stop_on in ("loss", "ce"):
        run = tmp_path / f"stop-{stop_on}"
        train_captioner(tiny_data, tiny_cam, run, TrainOptions(epochs=2, batch_size=8, stop_on=stop_on),
                        progress=False)
        evaluate(run, "val", progress=False)
        runs.append(run)
    result = compare_stopping(runs)
    assert [r["stop_on"] for r in result["rows"]] == ["loss", "ce"]
    for row in result["rows"]:
        assert 1 <= row["best_epoch"] <= row["epochs"] == 2 and row["val_ce"] > 0 and row["CIDEr-D"] >= 0
    page = stopping_markdown(result)
    assert page.count("\n| loss |") == 1 and page.count("\n| ce |") == 1


def test_a_quantity_the_model_does_not_validate_is_refused(tiny_data, tmp_path):
    with pytest.raises(ConfigError, match="--stop-on ce is not a validation quantity of this model"):
        train_cam(tiny_data, tmp_path / "cam", TrainOptions(epochs=1, batch_size=8, stop_on="ce"), progress=False)
    with pytest.raises(ConfigError, match="unknown --stop-on 'bleu'"):
        TrainOptions(stop_on="bleu")


def test_a_run_not_evaluated_on_val_is_refused_with_what_to_do(tiny_data, tiny_cam, tmp_path):
    run = tmp_path / "run"
    train_captioner(tiny_data, tiny_cam, run, TrainOptions(epochs=1, batch_size=8), progress=False)
    with pytest.raises(ConfigError, match="bila-model evaluate --run .* --split val"):
        compare_stopping([run])
