"""The dataset: generation, determinism, resume after kill -9, validation, grounding, bad input."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from bila_sim.config import GeneratorConfig, config_from_dict, load_config
from bila_sim.data import EpisodeRecord, InstanceRecord
from bila_sim.data.generate import encode_episode, episode_rng, generate
from bila_sim.data.replay import replay_frames
from bila_sim.data.schema import SCHEMA_VERSION, depth_from_mm, depth_to_mm
from bila_sim.data.shards import DatasetDir, DatasetError, ShardReader
from bila_sim.data.validate import check_tables, validate
from bila_sim.episode.run import run_episode
from bila_sim.errors import BilaError, ConfigError
from bila_sim.facts import FIRST_OBSTACLE_ID, TARGET_ID, ContactEvent, Outcome, Thing, is_collision
from bila_sim.language import Caption, describe
from bila_sim.language.grammar import required
from bila_sim.language.parse import caption_facts, involved_objects
from bila_sim.language.truth import false_facts
from bila_sim.report.card import write_card
from bila_sim.report.sheet import episode_sheet
from bila_sim.viz.fonts import japanese_font

SMALL = dataclasses.replace(GeneratorConfig(), dataset=dataclasses.replace(GeneratorConfig().dataset, shard_size=4))


def _cli(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True, **kwargs)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("data") / "ds"
    generate(out, 12, 2, 3, SMALL, progress=False)
    return out


@pytest.fixture(scope="module")
def grounding_set(tmp_path_factory) -> Path:
    """200 random episodes, the ones the caption checks run over."""
    out = tmp_path_factory.mktemp("grounding") / "ds"
    config = dataclasses.replace(GeneratorConfig(), dataset=dataclasses.replace(GeneratorConfig().dataset,
                                                                              shard_size=50))
    generate(out, 200, 2, 11, config, progress=False)
    return out


def test_same_seed_same_bytes_with_any_number_of_workers(dataset, tmp_path):
    generate(tmp_path / "one", 12, 1, 3, SMALL, progress=False)
    assert _files(tmp_path / "one") == _files(dataset)
    generate(tmp_path / "other", 12, 2, 4, SMALL, progress=False)
    assert _files(tmp_path / "other")["shard-00000.h5"] != _files(dataset)["shard-00000.h5"]


def test_validate_passes_and_replay_agrees(dataset):
    assert "checksums and schema valid" in validate(dataset)[0]
    episode = int(DatasetDir(dataset).splits()["cam"]["train"][0])
    done = _cli("replay", str(dataset), "--episode", str(episode))
    assert done.returncode == 0 and "events agree" in done.stdout, done.stdout + done.stderr


def test_validate_catches_a_truncated_shard(dataset, tmp_path):
    copy = tmp_path / "ds"
    copy.mkdir()
    for name, data in _files(dataset).items():
        (copy / name).write_bytes(data[: len(data) // 2] if name == "shard-00001.h5" else data)
    done = _cli("validate", str(copy))
    assert done.returncode == 2 and "shard-00001.h5" in done.stderr and done.stderr.count("\n") == 1


def test_validate_names_the_episode_of_a_flipped_byte(dataset, tmp_path):
    copy = tmp_path / "ds"
    copy.mkdir()
    for name, data in _files(dataset).items():
        (copy / name).write_bytes(data)
    with ShardReader(copy / "shard-00002.h5") as reader:
        row, index = 1, int(reader.column("index")[1])
        offset = reader.file["rgb"].id.get_chunk_info(row).byte_offset
    path = copy / "shard-00002.h5"
    data = bytearray(path.read_bytes())
    data[offset + 100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=rf"shard-00002.h5.*episode {index}\b"):
        validate(copy)


def test_kill_and_resume_loses_and_duplicates_nothing(dataset, tmp_path):
    out = tmp_path / "ds"
    config = tmp_path / "small.json"
    config.write_text(json.dumps({"dataset": {"shard_size": 4}}))
    args = [sys.executable, "-m", "bila_sim.cli", "generate", "--out", str(out), "--episodes", "12",
            "--workers", "2", "--seed", "3", "--config", str(config)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not list(out.glob("shard-*.h5")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the whole group: main process and workers
    proc.wait()
    assert not (out / "manifest.json").exists()
    done = subprocess.run(args, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not list(out.glob("*.tmp-*"))
    assert _files(out) == _files(dataset)


def test_every_caption_is_grounded_in_its_events(grounding_set):
    data = DatasetDir(grounding_set)
    total = collisions = 0
    for shard in data.manifest["shards"]:
        with ShardReader(grounding_set / shard["file"]) as reader:
            for row in range(len(reader)):
                e = reader.record(row)
                total += 1
                outcomes = list(e.outcomes)
                assert reader.outcomes(row) == e.outcomes and reader.instances(row) == e.instances
                assert e.collision == is_collision(outcomes)
                collisions += e.collision
                names = e.names
                assert names[TARGET_ID] == e.target
                for caption in e.captions:
                    text, stated = caption.text, caption.stated
                    assert set(stated) <= set(range(len(outcomes))), text
                    assert required(outcomes) <= set(stated), text
                    assert caption_facts(text, caption.lang) == caption.facts, text
                    assert false_facts(caption.facts, outcomes, e.things, e.destination, e.placement_surface) == []
                    involved = {names[TARGET_ID]} | {
                        names[i] for k in stated for i in (outcomes[k].subject, outcomes[k].object) if i >= 4}
                    assert involved_objects(text, caption.lang) | {names[TARGET_ID]} == involved, (text, involved)
                    if not e.collision:
                        assert not any(outcomes[k].kind in ("hit", "lands_on") for k in stated)
    assert total >= 190 and 0.2 < collisions / total < 0.9


@pytest.mark.slow
def test_every_caption_of_500_episodes_parses_back_to_its_facts_and_is_true(tmp_path):
    """The issue's bar: a 500-episode dataset, every caption's text read back to exactly its facts
    and every fact true of its episode (what `validate` checks, episode by episode)."""
    out = tmp_path / "ds"
    generate(out, 500, 2, 5, GeneratorConfig(), progress=False)
    report = validate(out)  # raises DatasetError naming the first caption that fails
    assert "checksums and schema valid" in report[0]


def test_splits_are_stratified_and_disjoint(grounding_set):
    data = DatasetDir(grounding_set)
    splits = data.splits()
    caption = splits["caption"]
    n = sum(len(v) for v in caption.values())
    assert len(caption["train"]) == round(n * 4186 / 5317) or abs(len(caption["train"]) - n * 4186 / 5317) < 1
    assert not set(caption["train"]) & set(caption["test"])
    assert "consistent" in validate(grounding_set)[-1]


@pytest.mark.parametrize("args, text", [
    (["--episodes", "-3"], "at least one episode"),
    (["--episodes", "4", "--workers", "0"], "at least one worker"),
    (["--episodes", "4", "--seed", "-1"], "non-negative"),
])
def test_bad_counts_are_refused(tmp_path, args, text):
    out = tmp_path / "ds"
    done = _cli("generate", "--out", str(out), *args)
    assert done.returncode == 2 and text in done.stderr and done.stderr.count("\n") == 1
    assert not out.exists()


def test_missing_output_parent_is_refused(tmp_path):
    done = _cli("generate", "--out", str(tmp_path / "no" / "ds"), "--episodes", "4")
    assert done.returncode == 2 and "does not exist" in done.stderr
    assert not (tmp_path / "no").exists()


@pytest.mark.parametrize("content, text", [
    ('{"policy": {"risk": 0.5}}', "unknown key policy.risk; valid keys are: candidates"),
    ('{"polcy": {}}', "unknown configuration section 'polcy'"),
    ('{"policy": {"risk_mix": 1.5}}', "risk_mix"),
    ('{"scene": {"destination": "bed"}}', "valid destination names"),
    ('{"dataset": {"shard_size": "big"}}', "shard_size"),
    ('{"policy": {', "not valid JSON"),
])
def test_bad_config_files_are_refused_before_anything_is_written(tmp_path, content, text):
    config = tmp_path / "bad.json"
    config.write_text(content)
    with pytest.raises(ConfigError, match=text):
        load_config(config)
    out = tmp_path / "ds"
    done = _cli("generate", "--out", str(out), "--episodes", "4", "--config", str(config))
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert not out.exists()


def test_a_preset_is_named_and_an_unknown_one_refused(tmp_path, monkeypatch):
    assert load_config("default").dataset.captioned == 5317  # what `make dataset` makes
    (tmp_path / "default").write_text('{"dataset": {"captioned": 7}}')
    monkeypatch.chdir(tmp_path)
    assert load_config("default").dataset.captioned == 7, "a file of that name comes before the preset"
    (tmp_path / "default").unlink()
    (tmp_path / "default").mkdir()  # as in data/, where `make dataset` writes data/default
    assert load_config("default").dataset.captioned == 5317, "a folder of that name is no configuration"
    out = tmp_path / "ds"
    done = _cli("generate", "--out", str(out), "--episodes", "4", "--config", "defualt")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert "one of the presets: default" in done.stderr and not out.exists()
    done = _cli("generate", "--out", str(out), "--episodes", "4", "--config", "default")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "more than the 4 episode attempts" in done.stderr and not out.exists()


def test_show_writes_a_sheet(dataset, tmp_path):
    episode = DatasetDir(dataset).splits()["caption"]["train"][0]
    done = _cli("show", str(dataset), "--episode", str(episode), "--out", str(tmp_path / "e.png"))
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"


def test_episode_sheet_draws_a_record_with_its_replayed_frames(dataset, tmp_path):
    data = DatasetDir(dataset)
    k = data.splits()["caption"]["train"][0]
    record = data.record(k)
    steps = (record.first_hit_step, record.steps - 1)
    report, frames = replay_frames(dataset, k, steps)
    assert report.agrees and sorted(frames) == sorted(steps) and frames[steps[0]].shape == record.rgb.shape
    assert not np.array_equal(frames[steps[0]], record.rgb)  # the hand is in view at the first hit
    episode_sheet(record, frames, report.agrees, tmp_path / "sheet.png")
    image = cv2.imread(str(tmp_path / "sheet.png"))
    assert image.shape == (1100, 1300, 3) and image.std() > 20
    with pytest.raises(BilaError, match="does not exist"):
        episode_sheet(record, frames, report.agrees, tmp_path / "no" / "sheet.png")
    font = japanese_font()  # the captions' Japanese is drawn with the font japanize-matplotlib ships
    assert font is not None and Path(font.get_file()).name == "ipaexg.ttf"


def test_episode_out_of_range_is_a_clear_error(dataset):
    done = _cli("replay", str(dataset), "--episode", "999")
    assert done.returncode == 2 and "out of range" in done.stderr


def test_depth_is_stored_in_millimetres_and_read_back_in_metres(dataset):
    data = DatasetDir(dataset)
    k = data.splits()["cam"]["train"][0]
    path, row = data.locate(k)
    with ShardReader(path) as reader:
        stored, stored_target = reader.file["depth"][row], reader.file["target_depth"][row]
        record = reader.record(row)
    assert stored.dtype == np.uint16 and 300 < np.median(stored) < 3000
    for metres, mm in ((record.depth, stored), (record.target_depth, stored_target)):
        assert metres.dtype == np.float32 and np.array_equal(metres, depth_from_mm(mm))
        hit = mm > 0
        assert np.allclose(metres[hit], mm[hit] / 1000.0) and np.isinf(metres[~hit]).all()  # inf: nothing hit
        assert np.array_equal(depth_to_mm(metres), mm)
    again = data.record(k)
    assert again.index == record.index == k and np.array_equal(again.depth, record.depth)


def test_a_stored_episode_is_a_typed_record(dataset):
    data = DatasetDir(dataset)
    k = data.splits()["caption"]["train"][0]
    e = data.record(k)
    size = e.rgb.shape[0]
    assert isinstance(e, EpisodeRecord) and e.index == k and e.collision is True
    assert e.rgb.shape == e.target_rgb.shape == (size, size, 3) and e.rgb.dtype == np.uint8
    assert e.segmentation.dtype == e.placement_map.dtype == np.uint8 and set(np.unique(e.placement_map)) <= {0, 255}
    assert e.attention.dtype == np.float32 and 0.0 <= e.attention.min() and e.attention.max() <= 1.0
    assert e.attention.max() > 0  # the geometric map saw the obstacles
    assert e.placement.shape == (4,) and e.placement_pixel.shape == (2,) and e.placement_mode in ("low", "high")
    assert e.head_intrinsics.shape == (3, 3) and e.head_extrinsics.shape == (4, 4)
    assert all(isinstance(i, InstanceRecord) for i in e.instances)
    assert [i.id for i in e.instances] == list(range(1, len(e.instances) + 1))
    assert [i.role for i in e.instances[:4]] == ["destination", "hand", "forearm", "target"]
    assert e.names[1] == e.destination and e.names[TARGET_ID] == e.target
    assert [i.id for i in e.obstacles] == list(range(FIRST_OBSTACLE_ID, FIRST_OBSTACLE_ID + e.n_obstacles))
    for inst in e.instances:
        seen = e.segmentation == inst.id
        assert inst.pixels == int(seen.sum())
        if inst.box is None:
            assert inst.pixels == 0
        else:  # x1, y1, x2, y2 (exclusive) around the instance's pixels
            ys, xs = np.nonzero(seen)
            assert inst.box == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    assert e.events and all(isinstance(x, ContactEvent) and x.a < x.b and x.onset <= x.offset for x in e.events)
    assert e.outcomes and all(isinstance(o, Outcome) for o in e.outcomes) and is_collision(e.outcomes)
    assert all(isinstance(c, Caption) for c in e.captions) and [c.lang for c in e.captions] == ["en"] * 5 + ["ja"] * 5
    assert e.texts("en") == [c.text for c in e.captions[:5]] and e.texts("ja") == [c.text for c in e.captions[5:]]
    assert 0 <= e.release_step < e.steps and e.first_hit_step == min(o.step for o in e.outcomes if o.kind == "hit")
    assert "<mujoco" in e.model_xml and e.initial_qpos.dtype == np.float64
    # schema 2: evidence of causes, caption facts, the objects' head-camera geometry
    assert all(isinstance(x.impulse, float) and x.impulse >= 0 for x in e.events)
    for o in e.outcomes:
        if o.evidence >= 0:
            shown = e.events[o.evidence]
            assert o.subject in (shown.a, shown.b) and shown.onset <= o.step and o.impulse == shown.impulse
        else:
            assert o.impulse == 0.0 and not o.evidenced
    assert all(c.facts and list(c.facts) == sorted(c.facts) for c in e.captions)
    assert all(isinstance(t, Thing) for t in e.things)
    assert [t.id for t in e.things] == [TARGET_ID, *(i.id for i in e.obstacles)]
    target, *obstacles = e.things
    assert target.name == e.target and target.board == -1 and target.edge_distance == np.inf
    for thing, inst in zip(obstacles, e.obstacles, strict=True):
        assert (thing.name, thing.pixels, thing.position) == (inst.name, inst.pixels, inst.position)
        assert thing.board >= 0 and np.isfinite(thing.edge_distance) and thing.position[2] > 0  # in front
    assert all(i.position is None and i.board == -1 for i in e.instances[:3])


def test_a_stored_episode_can_be_captioned_again(dataset):
    """`record.things` is everything the grammar needs: captions drawn again from a stored episode are
    true of it and their facts are what the parser reads back, as for the stored ones."""
    data = DatasetDir(dataset)
    for k in data.splits()["cam"]["train"][:4]:
        e = data.record(k)
        again = describe(list(e.outcomes), e.things, e.destination, e.placement_surface, np.random.default_rng(k),
                         n_refs=2)
        assert [c.lang for c in again] == ["en", "en", "ja", "ja"]
        for caption in (*e.captions, *again):
            assert tuple(caption_facts(caption.text, caption.lang)) == caption.facts, caption.text
            assert required(list(e.outcomes)) <= set(caption.stated), caption.text


def _as_version_1(source: Path, copy: Path) -> Path:
    """A copy of dataset ``source`` that says it is schema version 1 (manifest and shard attributes)."""
    copy.mkdir()
    for name, data in _files(source).items():
        (copy / name).write_bytes(data)
    manifest = json.loads((copy / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps({**manifest, "schema_version": 1}))
    for path in copy.glob("shard-*.h5"):
        with h5py.File(path, "r+") as f:
            f.attrs["schema_version"] = 1
    return copy


def test_a_version_1_dataset_is_refused_with_one_line_that_says_to_regenerate(dataset, tmp_path):
    old = _as_version_1(dataset, tmp_path / "old")
    for read in (DatasetDir, lambda p: ShardReader(p / "shard-00000.h5"), lambda p: write_card(p, tmp_path / "c.md")):
        with pytest.raises(DatasetError, match=f"schema version 1; this bila_sim reads version {SCHEMA_VERSION}: "
                                               ".*regenerate") as e:
            read(old)
        assert "\n" not in str(e.value) and str(old) in str(e.value) and "make dataset" in str(e.value)
    for command in (["validate", str(old)], ["replay", str(old), "--episode", "0"]):
        done = _cli(*command)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "schema version 1" in done.stderr


def test_validate_checks_evidence_facts_and_geometry(dataset):
    """`check_tables` names what is wrong with one episode's tables (validate calls it for every episode)."""
    data = DatasetDir(dataset)
    k = max(data.splits()["caption"]["train"], key=lambda i: len(data.record(i).outcomes))
    path, row = data.locate(k)
    with ShardReader(path) as reader:
        rows = {table: reader.table(table, row) for table in ("instances", "events", "outcomes", "captions")}
    assert check_tables(rows) is None

    def broken(table: str, column: str, i: int, value) -> str | None:
        copy = {t: {c: list(v) for c, v in cols.items()} for t, cols in rows.items()}
        copy[table][column][i] = value
        return check_tables(copy)

    outcomes = rows["outcomes"]
    assert "not one of its" in broken("outcomes", "evidence", 0, len(rows["events"]["a"]))
    if -1 in outcomes["evidence"]:
        assert "no evidence" in broken("outcomes", "impulse", outcomes["evidence"].index(-1), 0.5)
    if any(ev >= 0 for ev in outcomes["evidence"]):
        i = next(i for i, ev in enumerate(outcomes["evidence"]) if ev >= 0)
        assert "stores impulse" in broken("outcomes", "impulse", i, outcomes["impulse"][i] + 1.0)
        assert "names evidence" in broken("outcomes", "step", i, rows["events"]["onset"][outcomes["evidence"][i]] - 1)
    assert "has no facts" in broken("captions", "facts", 0, ())
    assert "states outcomes" in broken("captions", "stated", 0, (len(outcomes["kind"]),))
    target = rows["instances"]["id"].index(TARGET_ID)
    assert "no head-camera position" in broken("instances", "position", target, [np.nan] * 3)
    assert "board -1" in broken("instances", "board", target, 0)
    assert "must stand on a board" in broken("instances", "board", target + 1, -1)
    assert "only objects" in broken("instances", "position", 0, [0.0, 0.0, 1.0])
    assert "only objects" in broken("instances", "footprint", 0, [0.0, 0.0, 0.0])
    assert "footprint" in broken("instances", "footprint", target, [np.nan] * 3)


def test_an_episode_run_again_encodes_to_its_stored_bytes(dataset):
    """`encode_episode` of episode k run live from (seed, k) has the checksum the shard stores."""
    data = DatasetDir(dataset)
    config = config_from_dict(data.manifest["config"])
    k = data.splits()["caption"]["train"][0]
    episode = run_episode(k, episode_rng(data.seed, k), config.scene, config.policy, config.motion,
                          config.attention.provider_instance(), config.dataset.captions_per_episode)
    encoded = encode_episode(episode)
    path, row = data.locate(k)
    with ShardReader(path) as reader:
        stored = reader.encoded(row)
        assert encoded.strings["sha256"] == reader.column("sha256")[row] == stored.digest()
    assert encoded.digest() == stored.digest()
    as_stored = [dataclasses.replace(o, impulse=float(np.float32(o.impulse))) for o in episode.outcomes]
    assert as_stored == list(data.record(k).outcomes)  # impulses are stored as float32


def test_depth_conversion_rounds_to_millimetres_and_keeps_nothing_hit():
    depth = np.array([[0.3004, 1.2346, np.inf], [65.535, 65.6, np.nan]], np.float32)
    mm = depth_to_mm(depth)
    assert mm.dtype == np.uint16 and mm.tolist() == [[300, 1235, 0], [65535, 0, 0]]  # 0: nothing (in range) hit
    back = depth_from_mm(mm)
    assert back.dtype == np.float32 and np.allclose(back[0, :2], [0.3, 1.235]) and back[1, 0] == np.float32(65.535)
    assert np.isinf(back[0, 2]) and np.isinf(back[1, 1:]).all()


def test_parts_made_apart_and_gathered_equal_one_run(dataset, tmp_path):
    for i in (0, 1):
        generate(tmp_path / f"part{i}", 12, 1, 3, SMALL, progress=False, part=(i, 2))
        assert not (tmp_path / f"part{i}" / "manifest.json").exists()
    gathered = tmp_path / "all"
    gathered.mkdir()
    for shard in sorted(tmp_path.glob("part*/shard-*.h5")):
        (gathered / shard.name).write_bytes(shard.read_bytes())
    summary = generate(gathered, 12, 1, 3, SMALL, progress=False)
    assert summary.generated == 0 and _files(gathered) == _files(dataset)


def test_asking_for_fewer_episodes_than_were_made_loses_nothing(dataset, tmp_path):
    copy = tmp_path / "ds"
    copy.mkdir()
    for name, data in _files(dataset).items():
        (copy / name).write_bytes(data)
    with pytest.raises(ConfigError, match="beyond --episodes 4"):
        generate(copy, 4, 1, 3, SMALL, progress=False)
    assert _files(copy) == _files(dataset)


def test_generating_after_rendering_in_the_same_process_does_not_hang(tmp_path):
    """A notebook previews a scene, then generates with workers: a forked worker would inherit the GL
    context and hang in EGL, so such a process spawns its workers."""
    script = tmp_path / "render_then_generate.py"
    script.write_text("\n".join([
        "import sys",
        "from bila_sim.config import GeneratorConfig",
        "from bila_sim.data.generate import generate",
        "from bila_sim.world.scene import make_scene",
        "if __name__ == '__main__':",
        "    scene = make_scene(0, destination='desk')",
        "    scene.observe()",
        "    scene.close()",
        "    print(generate(sys.argv[1], 4, 2, 0, GeneratorConfig(), progress=False).stats.episodes)",
    ]) + "\n")
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "out")], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert DatasetDir(tmp_path / "out").manifest["episodes"] == int(done.stdout.split()[-1])
