"""`bila-model cam-report`: a CAM's metrics beside the rules that learn nothing, on the same episodes."""

import subprocess
import sys

import numpy as np
import pytest

from bila_model.experiments.cam_report import cam_base_rates, cam_report, cam_report_markdown
from bila_model.inputs import load_arrays
from bila_sim import DatasetDir
from bila_sim.data import load_facts
from bila_sim.errors import ConfigError


def test_the_placement_mode_rule_is_scored_on_the_episodes_of_the_split(tiny_data):
    rates = cam_base_rates(tiny_data, "cam", "train", progress=False)
    indices = DatasetDir(tiny_data).splits()["cam"]["train"]
    arrays = load_arrays(tiny_data, indices, progress=False)
    mode = {e.index: e.placement_mode for e in load_facts(tiny_data).episodes}
    y = arrays.collision[arrays.rows(indices)].astype(bool)
    high = np.array([mode[k] == "high" for k in indices])
    assert rates["placement mode"]["accuracy"] == pytest.approx((high == y).mean())
    assert rates["always collides"]["accuracy"] == pytest.approx(y.mean())
    assert 0.0 <= rates["overlap rule"]["touch_f1"] <= 1.0
    density = rates["placement map"]["density"]
    assert np.isnan(density) or density > 0


def test_the_report_puts_each_run_beside_the_base_rates(tiny_data, tiny_cam, tmp_path):
    report = cam_report(tiny_data, [tiny_cam], "val", progress=False)
    assert report["split"] == "cam" and report["episodes"] == len(DatasetDir(tiny_data).splits()["cam"]["val"])
    (name, metrics), = report["runs"].items()
    assert "(supervised)" in name and {"accuracy", "auroc", "density", "touch_f1"} <= set(metrics)
    chance = report["chance"]
    assert 0 < chance["episodes"] <= report["episodes"]
    assert set(chance["base_rates"]) == {"mode_prior", "overlap", "swept", "ceiling"}
    for row, scores in [(name, chance["runs"][name]), *chance["base_rates"].items()]:
        assert 0 <= scores["collision_brier"] <= 1
        assert (scores["touched_brier"] is None) == (row == "mode_prior")  # the mode says nothing of which
    assert set(chance["hard"]["episodes"]) <= set(DatasetDir(tiny_data).splits()["cam"]["val"])
    page = cam_report_markdown(report)
    assert "| base rate: placement mode |" in page and f"| {name} |" in page
    assert "| base rate: ceiling |" in page and "Against the noisy rollouts" in page
    with pytest.raises(ConfigError, match="has no split cam/tests"):
        cam_report(tiny_data, [tiny_cam], "tests", progress=False)
    done = subprocess.run([sys.executable, "-m", "bila_model.cli", "cam-report", "--data", str(tiny_data),
                           "--cam", str(tiny_cam), "--part", "val", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "cam-report-cam-val.md").exists() and (tmp_path / "cam-report-cam-val.json").exists()
