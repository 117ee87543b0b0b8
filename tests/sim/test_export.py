"""`bila-sim export --format hf`: a Hugging Face parquet folder, loaded back with `datasets` and
compared field by field with the typed records; bad input is one line and exit status 2."""

import subprocess
import sys

import numpy as np
import pytest

from bila_sim.cli import main
from bila_sim.data import DatasetDir, depth_from_mm, export
from bila_sim.errors import ConfigError

datasets = pytest.importorskip("datasets", reason="the Hugging Face export needs bila[hf] (datasets)")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def exported(tiny_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("hf") / "tiny-hf"
    done = _cli("export", str(tiny_data), "--format", "hf", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert f"wrote {out} (hf): {len(DatasetDir(tiny_data).splits())} configurations" in done.stdout
    return out


def _assert_row_is_record(row: dict, record) -> None:
    for name in ("index", "room", "destination", "target", "collision", "n_obstacles", "placement_surface",
                 "placement_mode", "steps", "release_step", "first_hit_step"):
        assert row[name] == getattr(record, name), name
    assert row["placement_score"] == pytest.approx(record.placement_score, abs=0)
    for name in ("rgb", "target_rgb", "segmentation", "placement_map"):
        assert np.array_equal(np.array(row[name]), getattr(record, name)), name
    assert np.array_equal(np.array(row["attention"]).astype(np.float32) / 255.0, record.attention)
    assert np.array_equal(depth_from_mm(np.array(row["depth_mm"]).astype(np.uint16)), record.depth)
    assert np.array_equal(depth_from_mm(np.array(row["target_depth_mm"]).astype(np.uint16)), record.target_depth)
    assert np.array_equal(row["placement"], record.placement)
    assert np.array_equal(np.array(row["placement_pixel"], np.float32), record.placement_pixel)
    for name in ("head_intrinsics", "head_extrinsics", "target_intrinsics", "target_extrinsics"):
        assert np.array_equal(np.array(row[name], np.float32), getattr(record, name)), name
    assert row["captions_en"] == record.texts("en") and row["captions_ja"] == record.texts("ja")
    assert [(c["lang"], c["text"], tuple(c["stated"]), tuple(c["facts"])) for c in row["captions"]] == \
        [(c.lang, c.text, c.stated, c.facts) for c in record.captions]
    assert [(o["kind"], o["subject"], o["object"], o["step"], o["cause"], o["evidence"], o["impulse"])
            for o in row["outcomes"]] == \
        [(o.kind, o.subject, o.object, o.step, o.cause, o.evidence, o.impulse) for o in record.outcomes]
    assert [(i["id"], i["name"], i["role"], i["pixels"], i["board"], i["edge_distance"]) for i in row["instances"]] == \
        [(i.id, i.name, i.role, i.pixels, i.board, i.edge_distance) for i in record.instances]
    assert [None if i["position"] is None else tuple(i["position"]) for i in row["instances"]] == \
        [i.position for i in record.instances]
    assert [None if i["box"] is None else tuple(i["box"]) for i in row["instances"]] == \
        [i.box for i in record.instances]
    assert [(e["a"], e["b"], e["onset"], e["offset"], e["impulse"]) for e in row["events"]] == \
        [(e.a, e.b, e.onset, e.offset, e.impulse) for e in record.events]
    assert np.allclose([e["peak_force"] for e in row["events"]], [e.peak_force for e in record.events], rtol=0)
    f = record.futures
    if f is None:
        assert np.isnan(row["p_collision"]) and row["rollouts"] == [] and row["probabilities"] == []
        return
    assert row["p_collision"] == np.float32(f.p("collision")) and row["futures_stable"] == f.stable
    assert {(p["kind"], p["subject"], p["object"]): p["p"] for p in row["probabilities"]} == \
        {key: float(np.float32(p)) for key, p in f.probabilities.items()}
    assert [(x["rollout"], x["status"], [(o["kind"], o["subject"], o["object"], o["step"]) for o in x["outcomes"]])
            for x in row["rollouts"]] == \
        [(x.index, x.status, [(o.kind, o.subject, o.object, o.step) for o in x.outcomes]) for x in f.rollouts]
    assert [(c["lang"], c["text"], tuple(c["facts"])) for c in row["hedged_captions"]] == \
        [(c.lang, c.text, c.facts) for c in f.captions]
    assert np.array_equal(np.array([x["noise"] for x in row["rollouts"]], np.float32),
                          np.array([x.noise for x in f.rollouts], np.float32))


def test_loads_back_with_datasets_and_equals_the_records(tiny_data, exported, tmp_path):
    data = DatasetDir(tiny_data)
    splits = data.splits()
    loaded = datasets.load_dataset("parquet", data_dir=str(exported / "caption"), cache_dir=str(tmp_path))
    assert set(loaded) == {"train", "validation", "test"}
    assert isinstance(loaded["train"].features["rgb"], datasets.Image)
    for split, part in (("train", "train"), ("validation", "val"), ("test", "test")):
        assert loaded[split]["index"] == splits["caption"][part]
    for row in [*loaded["train"], *loaded["test"]]:
        _assert_row_is_record(row, data.record(row["index"]))
    assert any(row["rollouts"] for row in loaded["test"])  # caption/test is in cam/test: the most rollouts


def test_every_split_is_a_configuration_named_in_the_readme(tiny_data, exported, tmp_path):
    splits = DatasetDir(tiny_data).splits()
    assert sorted(p.name for p in exported.iterdir() if p.is_dir()) == sorted(splits)
    for config in splits:
        loaded = datasets.load_dataset(str(exported), config, cache_dir=str(tmp_path))
        assert {s: loaded[s]["index"] for s in loaded} == \
            {"train": splits[config]["train"], "validation": splits[config]["val"], "test": splits[config]["test"]}
    default = datasets.load_dataset(str(exported), cache_dir=str(tmp_path))  # README: caption is the default
    assert default["train"]["index"] == splits["caption"]["train"]
    assert (exported / "bila_manifest.json").read_bytes() == (tiny_data / "manifest.json").read_bytes()


def test_one_split_in_several_files(tiny_data, tmp_path):
    out = tmp_path / "cam"
    report = export(tiny_data, out, "hf", splits=["cam"], rows_per_file=5)
    train = DatasetDir(tiny_data).splits()["cam"]["train"]
    assert report.rows == {"cam": {"train": len(train), "validation": 2, "test": 3}}
    files = sorted(p.name for p in (out / "cam").glob("train-*.parquet"))
    assert len(files) == -(-len(train) // 5) and files[0] == f"train-00000-of-{len(files):05d}.parquet"
    loaded = datasets.load_dataset("parquet", data_dir=str(out / "cam"), cache_dir=str(tmp_path / "cache"))
    assert loaded["train"]["index"] == train


def test_bad_input_is_one_line_and_exit_2(tiny_data, exported, tmp_path, capsys):
    data = str(tiny_data)
    cases = [
        ((data, "--format", "parquet", "--out", str(tmp_path / "a")), "unknown export format 'parquet'"),
        ((data, "--format", "hf", "--out", str(tmp_path / "b"), "--workers", "2"), "only --format lerobot takes"),
        ((data, "--format", "hf", "--out", str(exported)), "already exists"),
        ((data, "--format", "hf", "--out", str(tmp_path / "c"), "--split", "nope"), "unknown split 'nope'"),
        ((data, "--format", "hf", "--out", str(tmp_path / "no" / "d")), "does not exist"),
        ((str(tmp_path / "missing"), "--format", "hf", "--out", str(tmp_path / "e")), "is not a folder"),
    ]
    for args, message in cases:
        assert main(["export", *args]) == 2  # the command line's own error path (in-process: quick)
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("bila-sim: error: ") and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing half-written anywhere
    with pytest.raises(ConfigError, match="rows_per_file"):
        export(tiny_data, tmp_path / "f", rows_per_file=0)
    with pytest.raises(ConfigError, match="only the hf export takes it"):
        export(tiny_data, tmp_path / "g", "lerobot", rows_per_file=5)
