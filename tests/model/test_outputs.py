"""bila_model.experiments.outputs: a captioner run's per-episode CAM outputs and error categories, for the browser."""

import json

import numpy as np
import pytest

from bila_model.experiments.analysis import OTHERS, SERIOUS
from bila_model.experiments.figures import cam_overlay
from bila_model.experiments.outputs import main, write_outputs
from bila_model.train import TrainOptions, train_captioner
from bila_sim.data import DatasetDir
from bila_sim.errors import BilaError, ConfigError
from bila_sim.language import display_name
from bila_sim.report.browse import read_run


@pytest.fixture(scope="module")
def cap(tiny_data, tiny_cam, tmp_path_factory):
    """A captioner trained one epoch on the tiny dataset, with an evaluation of its test split written the way
    `bila-model evaluate` writes one: the first episode predicted as its first reference, the others as safe."""
    run = tmp_path_factory.mktemp("outputs") / "cap"
    train_captioner(tiny_data, tiny_cam, run, TrainOptions(epochs=1, batch_size=8), progress=False)
    data = DatasetDir(tiny_data)
    rows, cider = [], {}
    for i, k in enumerate(data.splits()["caption"]["test"]):
        record = data.record(k)
        refs = record.texts("en")
        safe = (f"the {display_name(record.target, 'en')} will be placed on the "
                f"{display_name(record.destination, 'en')} without touching anything")
        rows.append({"episode": k, "prediction": refs[0] if i == 0 else safe, "references": refs})
        cider[str(k)] = 10.0 if i == 0 else 0.1
    (run / "predictions-test-beam1.json").write_text(json.dumps(rows), encoding="utf-8")
    (run / "metrics-test-beam1.json").write_text(json.dumps({"CIDEr-D": 5.0, "per_item": {"CIDEr-D": cider}}),
                                                 encoding="utf-8")
    return run


def test_cam_outputs_are_the_cams_own(cap, tiny_data, tiny_cam):
    paths = write_outputs(cap, "test", progress=False)
    assert [p.name for p in paths] == ["cam-test.json", "categories-test-beam1.json"]
    cam = json.loads(paths[0].read_text(encoding="utf-8"))
    data = DatasetDir(tiny_data)
    test = data.splits()["caption"]["test"]
    assert [e["episode"] for e in cam["episodes"]] == test and cam["split"] == "test"
    for e in cam["episodes"]:
        record = data.record(e["episode"])
        attention = np.asarray(e["attention"])
        assert attention.shape == (14, 14) and (attention >= 0).all() and 0 <= e["p_collision"] <= 1
        assert e["collision"] == record.collision
        _, p = cam_overlay(tiny_cam, tiny_data, e["episode"], record.rgb)  # what the figures compute, alone
        assert abs(p - e["p_collision"]) < 1e-3


def test_every_prediction_gets_its_error_category(cap):
    write_outputs(cap, "test", progress=False)
    categories = json.loads((cap / "categories-test-beam1.json").read_text(encoding="utf-8"))
    rows = categories["episodes"]
    assert rows[0]["category"] == OTHERS and rows[0]["cider"] == 10.0
    assert all(r["category"] == SERIOUS and "safe" in r["reason"] for r in rows[1:])
    assert sum(categories["counts"].values()) == len(rows) and categories["lang"] == "en"


def test_the_browser_reads_them(cap, tiny_data):
    write_outputs(cap, "test", progress=False)
    (evaluation,) = read_run(cap)
    test = DatasetDir(tiny_data).splits()["caption"]["test"]
    assert sorted(evaluation.cam) == sorted(test) == sorted(evaluation.categories) == sorted(evaluation.predictions)
    assert evaluation.evaluation.notes == () and evaluation.scores[test[0]]["CIDEr-D"] == 10.0


def test_the_command_line_and_its_errors(cap, tiny_cam, capsys):
    assert main(["--run", str(cap), "--split", "test"]) == 0
    out = capsys.readouterr().out
    assert "cam-test.json" in out and "1 evaluation(s) categorised" in out
    assert main(["--run", str(tiny_cam)]) == 2
    err = capsys.readouterr().err
    assert "is a 'cam' run" in err and err.count("\n") == 1 and err.startswith("bila-model: error: ")
    bad = cap / "predictions-val-broken.json"
    bad.write_text(json.dumps({"not": "rows"}), encoding="utf-8")
    try:
        with pytest.raises(BilaError, match="not a predictions file"):
            write_outputs(cap, "val", progress=False)
    finally:
        bad.unlink()
    with pytest.raises(ConfigError, match="unknown split"):
        write_outputs(cap, "nope", progress=False)
