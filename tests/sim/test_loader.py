"""EpisodeDataset: the chosen fields of a split, equal to the typed records, through a real
torch DataLoader with 2 workers under spawn, forkserver and fork; bad input is a one-line error."""

import multiprocessing as mp
import os
import pickle

import numpy as np
import pytest

from bila_sim.data import FIELDS, VARIABLE_FIELDS, DatasetDir, DatasetError, EpisodeDataset, collate
from bila_sim.errors import ConfigError


def _same(value, expected) -> bool:
    if isinstance(expected, np.ndarray):
        return bool(np.array_equal(np.asarray(value), expected, equal_nan=expected.dtype.kind == "f"))
    return value == expected


def _rollouts(futures) -> list | None:
    return None if futures is None else [(r.index, r.noise.tolist(), r.status, r.outcomes) for r in futures.rollouts]


def _expected(record, name: str):
    if name in ("captions_en", "captions_ja"):
        return record.texts(name[-2:])
    if name == "p_collision":
        return record.futures.p("collision") if record.futures else float("nan")
    if name == "futures":
        return _rollouts(record.futures)
    if name.startswith("hedged_captions_"):
        return [c.text for c in record.futures.captions if c.lang == name[-2:]] if record.futures else []
    return getattr(record, name)


def test_every_field_equals_the_typed_record(tiny_data):
    data = DatasetDir(tiny_data)
    dataset = EpisodeDataset(tiny_data, "cam", "val", fields=FIELDS)
    assert dataset.indices == data.splits()["cam"]["val"] and len(dataset) == len(dataset.indices) > 0
    for i, index in enumerate(dataset.indices):
        item, record = dataset[i], data.record(index)
        assert list(item) == list(FIELDS)
        assert record.futures is not None  # cam/val episodes get the futures' most rollouts
        for name in FIELDS:
            value = _rollouts(item[name]) if name == "futures" else item[name]
            if name == "p_collision":
                assert value == _expected(record, name) and 0.0 <= value <= 1.0
                continue
            assert _same(value, _expected(record, name)), name
    assert dataset[-1]["index"] == dataset.indices[-1]
    with pytest.raises(IndexError):
        dataset[len(dataset)]


def test_every_episode_and_a_transform(tiny_data):
    data = DatasetDir(tiny_data)
    stored = sorted(i for part in data.splits()["cam"].values() for i in part)
    dataset = EpisodeDataset(tiny_data, split=None, fields=("index",), transform=_index_of)
    assert dataset.indices == stored and [dataset[i] for i in range(len(dataset))] == stored


def _index_of(item: dict) -> int:
    return item["index"]


def _with_pid(item: dict) -> dict:
    return {**item, "pid": os.getpid()}


def test_pickles_without_open_files_and_reopens_in_each_process(tiny_data):
    dataset = EpisodeDataset(tiny_data, "caption", "train", fields=("index", "rgb"))
    assert dataset._readers == {}  # nothing opened by the constructor
    first = dataset[0]
    assert dataset._readers  # the parent now holds an open shard ...
    clone = pickle.loads(pickle.dumps(dataset))  # ... which does not travel
    assert clone._readers == {} and clone._pid is None
    assert np.array_equal(clone[0]["rgb"], first["rgb"])
    dataset.close()
    assert dataset._readers == {} and dataset[0]["index"] == first["index"]


def test_collate_without_torch_keeps_variable_fields_as_lists(tiny_data):
    dataset = EpisodeDataset(tiny_data, "caption", "train", fields=("rgb", "collision", "room", "outcomes"))
    batch = collate([dataset[0], dataset[1]])
    assert list(batch) == ["rgb", "collision", "room", "outcomes"]
    assert len(batch["rgb"]) == 2 and batch["rgb"].shape[1:] == dataset[0]["rgb"].shape
    assert len(batch["room"]) == 2 and batch["outcomes"] == [dataset[0]["outcomes"], dataset[1]["outcomes"]]
    assert "outcomes" in VARIABLE_FIELDS


@pytest.mark.parametrize("method", ["spawn", "forkserver", "fork"])
def test_dataloader_with_two_workers(tiny_data, method):
    """Every process start method: the parent has read (and holds open shards) before the
    workers start, and the batches equal the records."""
    torch = pytest.importorskip("torch", reason="the DataLoader needs bila[model] (torch)")
    if method not in mp.get_all_start_methods():
        pytest.skip(f"no {method} start method on this platform")
    from torch.utils.data import DataLoader

    fields = ("index", "rgb", "depth", "collision", "head_intrinsics", "room", "captions_en", "outcomes")
    dataset = EpisodeDataset(tiny_data, "cam", "train", fields=fields, transform=_with_pid)
    dataset[0]  # open a shard in the parent first
    loader = DataLoader(dataset, batch_size=4, num_workers=2, collate_fn=dataset.collate,
                        multiprocessing_context=method)
    batches = list(loader)
    assert [i for b in batches for i in b["index"].tolist()] == dataset.indices
    pids = {pid for b in batches for pid in b["pid"].tolist()}
    assert len(pids) == 2 and os.getpid() not in pids  # two workers did the reading
    data = DatasetDir(tiny_data)
    batch = batches[-1]
    assert isinstance(batch["rgb"], torch.Tensor) and batch["rgb"].dtype == torch.uint8
    assert batch["depth"].dtype == torch.float32 and batch["collision"].dtype == torch.bool
    for j, index in enumerate(batch["index"].tolist()):
        record = data.record(index)
        assert np.array_equal(batch["rgb"][j].numpy(), record.rgb)
        assert np.array_equal(batch["depth"][j].numpy(), record.depth)
        assert bool(batch["collision"][j]) == record.collision
        assert np.array_equal(batch["head_intrinsics"][j].numpy(), record.head_intrinsics)
        assert batch["room"][j] == record.room
        assert batch["captions_en"][j] == record.texts("en") and batch["outcomes"][j] == record.outcomes


def test_bad_input_is_a_one_line_error(tiny_data, tmp_path):
    with pytest.raises(ConfigError, match="unknown split 'nope'.*caption"):
        EpisodeDataset(tiny_data, "nope", "train")
    with pytest.raises(ConfigError, match="unknown part 'validation'.*train, val, test"):
        EpisodeDataset(tiny_data, "caption", "validation")
    with pytest.raises(ConfigError, match="unknown field 'pixels'.*rgb"):
        EpisodeDataset(tiny_data, "caption", "train", fields=("rgb", "pixels"))
    with pytest.raises(ConfigError, match="no fields"):
        EpisodeDataset(tiny_data, "caption", "train", fields=())
    with pytest.raises(DatasetError, match="not a folder"):
        EpisodeDataset(tmp_path / "missing")
    for error in (ConfigError, DatasetError):
        assert "\n" not in str(error("x"))
