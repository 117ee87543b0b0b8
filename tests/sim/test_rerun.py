"""Rerun recordings of stored episodes (`bila_sim.report.rerun`, ``bila-sim show --rerun``), read back with rerun's
own reader (`rerun.chunk.RrdReader`: rerun-sdk 0.47 has no ``rerun.dataframe`` any more) and checked against the
record and against an independent replay."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from bila_sim.cli import main
from bila_sim.data import DatasetDir
from bila_sim.data.replay import replay
from bila_sim.errors import MissingDependencyError
from bila_sim.report import rerun as recordings
from bila_sim.report.views import distinct_labels
from bila_sim.world.physics import TIMESTEP

pytest.importorskip("rerun", reason="recordings need rerun-sdk (pip install 'bila[rerun]')")
from rerun.chunk import RrdReader  # noqa: E402


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True)


def _read(path: Path) -> dict[str, list[dict]]:
    """Every row the recording's chunks hold, as dicts of column name to value, by entity path."""
    rows: dict[str, list[dict]] = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        table = chunk.to_record_batch().to_pydict()
        names = [n for n in table if n != "rerun.controls.RowId"]
        rows[chunk.entity_path] += [{n: table[n][i] for n in names} | {"static": chunk.is_static}
                                    for i in range(chunk.num_rows)]
    return rows


@pytest.fixture(scope="module")
def recorded(tiny_data, tmp_path_factory) -> tuple[int, Path, str, dict[str, list[dict]]]:
    """The collision episode of the tiny dataset with the most outcomes, recorded by ``bila-sim show --rerun``:
    its index, the file, what the command printed, and the file's rows."""
    data = DatasetDir(tiny_data)
    every = sorted(k for parts in data.splits()["cam"].values() for k in parts)
    k = max((j for j in every if data.record(j).collision),
            key=lambda j: (len(data.record(j).outcomes), len(data.record(j).events), -j))
    out = tmp_path_factory.mktemp("rerun") / f"{k}.rrd"
    done = _cli("show", str(tiny_data), "--episode", str(k), "--rerun", str(out))
    assert done.returncode == 0, done.stderr
    return k, out, done.stdout, _read(out)


def test_show_writes_one_recording_and_says_so(recorded):
    k, out, stdout, _ = recorded
    assert stdout.count("\n") == 1 and stdout.startswith(f"wrote {out} (") and "replay agrees" in stdout
    assert [p.name for p in out.parent.iterdir()] == [out.name]  # written under a temporary name, then renamed


def test_the_recording_holds_the_scene_the_contacts_and_the_outcomes(recorded, tiny_data):
    k, _, _, rows = recorded
    record = DatasetDir(tiny_data).record(k)
    names = recordings.entity_names(record)
    bodies = ["target", "hand", "forearm", *(names[i.id] for i in record.obstacles)]
    for body in bodies:  # each moving body has a pose over time and its geoms once, in its own frame
        assert any(not r["static"] and r.get("Transform3D:translation") for r in rows[f"/world/{body}"]), body
        geoms = [p for p in rows if p.startswith(f"/world/{body}/")]
        assert geoms and all(r["static"] for p in geoms for r in rows[p]), body
    assert any("Mesh3D:vertex_positions" in r for p in rows if p.startswith("/world/target/") for r in rows[p])
    assert any("Boxes3D:half_sizes" in r for p in rows if p.startswith("/world/destination/") for r in rows[p])
    for path in ("/world/head_camera/rgb", "/world/head_camera/depth", "/world/head_camera/segmentation",
                 "/world/head_camera/replay", "/world/plan/placement", "/world/plan/approach", "/episode"):
        assert rows[path], path
    contacts = sorted((p for p in rows if p.startswith("/world/contacts/")), key=lambda p: int(p.rsplit("/", 1)[1]))
    assert len(contacts) == len(record.events) > 0
    for path, event in zip(contacts, record.events, strict=True):
        (row,) = rows[path]
        assert row["step"] == event.onset and len(row["Points3D:positions"]) == 1
        assert np.allclose(row["Points3D:positions"][0], np.float32(event.location))
        assert row["Points3D:radii"][0] == pytest.approx(recordings.contact_radius(event.impulse), rel=1e-6)
    said = [(r["step"], r["TextLog:text"][0]) for r in rows["/outcomes"]]
    labels = distinct_labels(record.names)
    assert said == [(o.step, recordings.outcome_text(record, i, labels)) for i, o in enumerate(record.outcomes)]
    assert any(o.cause >= 0 for o in record.outcomes) and any("(after: " in text for _, text in said)
    document = rows["/episode"][0]["TextDocument:text"][0]
    assert all(text in document for text in record.texts("en") + record.texts("ja"))
    assert ("**collision**" in document) == bool(record.collision)
    assert rows["/replay"][0]["TextLog:text"][0].startswith("the replay reproduces")


def test_the_step_timeline_spans_the_episode_and_sim_time_follows_it(recorded, tiny_data):
    k, _, _, rows = recorded
    record = DatasetDir(tiny_data).record(k)
    steps = [r["step"] for path in rows for r in rows[path] if "step" in r]
    assert min(steps) == 0 and max(steps) == record.steps - 1
    target = rows["/world/target"]
    logged = [r["step"] for r in target]
    assert set(range(0, record.steps, recordings.POSE_EVERY)) <= set(logged)
    assert {o.step for o in record.outcomes} | {e.onset for e in record.events} <= set(logged)
    assert all(abs(r["sim_time"].total_seconds() - r["step"] * TIMESTEP) < 1e-9 for r in target)


def test_the_targets_pose_is_that_of_an_independent_replay(recorded, tiny_data):
    k, _, _, rows = recorded
    record = DatasetDir(tiny_data).record(k)
    wanted = {0, record.outcomes[0].step, record.steps - 1}
    seen = {}

    def watch(scene, step):
        if step in wanted:
            seen[step] = scene.body_pose("target")

    assert replay(tiny_data, k, watch).agrees
    logged = {r["step"]: r for r in rows["/world/target"]}
    for step, (position, wxyz) in seen.items():
        assert np.array_equal(np.float32(logged[step]["Transform3D:translation"][0]), np.float32(position))
        assert np.array_equal(np.float32(logged[step]["Transform3D:quaternion"][0]), np.float32(wxyz[[1, 2, 3, 0]]))


def test_the_head_camera_is_where_the_record_says_and_shows_what_it_stored(recorded, tiny_data):
    k, _, _, rows = recorded
    record = DatasetDir(tiny_data).record(k)
    camera = next(r for r in rows["/world/head_camera"] if "Pinhole:image_from_camera" in r)
    # Rerun stores 3x3 matrices column by column.
    assert np.allclose(np.reshape(camera["Pinhole:image_from_camera"][0], (3, 3)).T, record.head_intrinsics)
    assert camera["Pinhole:camera_xyz"][0] == [3, 2, 5]  # right, down, forward: the stored extrinsics' OpenCV axes
    assert np.allclose(np.reshape(camera["Transform3D:mat3x3"][0], (3, 3)).T, record.head_extrinsics[:3, :3])
    assert np.allclose(camera["Transform3D:translation"][0], record.head_extrinsics[:3, 3])
    (segmentation,) = rows["/world/head_camera/segmentation"]
    assert segmentation["step"] == 0
    assert np.array_equal(np.asarray(segmentation["SegmentationImage:buffer"][0], np.uint8),
                          record.segmentation.ravel())
    labels = next(r for r in rows["/world/head_camera"] if "AnnotationContext:context" in r)
    ids = {c["class_id"] for c in labels["AnnotationContext:context"][0]}
    assert ids == {0} | {i.id for i in record.instances}


def test_bad_requests_are_refused_in_one_line_and_leave_no_file(tiny_data, tmp_path, capsys, monkeypatch):
    for out, message in [(tmp_path / "x.rr", "name it .rrd"), (tmp_path / "no" / "x.rrd", "does not exist")]:
        assert main(["show", str(tiny_data), "--episode", "0", "--rerun", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert main(["show", str(tiny_data), "--episode", "0"]) == 2 and "--rerun" in capsys.readouterr().err

    def broken(*args, **kwargs):
        raise RuntimeError("the replay failed")

    monkeypatch.setattr(recordings, "replay", broken)
    with pytest.raises(RuntimeError, match="the replay failed"):
        recordings.episode_recording(tiny_data, 0, tmp_path / "x.rrd")
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_a_missing_other_or_switched_off_rerun_sdk_is_named_with_what_to_do(monkeypatch):
    monkeypatch.setenv("RERUN", "off")  # rerun-sdk would write nothing
    assert recordings.rerun_unavailable() == ("rerun-sdk is switched off here (RERUN=off): unset RERUN to write "
                                              "recordings")
    monkeypatch.delenv("RERUN")
    assert recordings.rerun_unavailable() is None

    def absent(name):
        raise recordings.importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(recordings.importlib.metadata, "version", absent)
    assert "pip install 'bila[rerun]'" in recordings.rerun_unavailable()
    with pytest.raises(MissingDependencyError, match=r"bila\[rerun\]"):
        recordings.require_rerun()
    monkeypatch.setattr(recordings.importlib.metadata, "version", lambda name: "0.46.2")
    assert "need rerun-sdk 0.47 (this is 0.46.2)" in recordings.rerun_unavailable()
