"""The zarr store: round trip, chunking, atomic episodes, and clear errors naming the damaged file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fixtures_data import make_synthetic_store, synthetic_episode

from mtlfd.data import store
from mtlfd.data.schema import FRAME_CHUNK, SCHEMA_VERSION


def test_round_trip_keeps_every_array(tmp_path):
    root = make_synthetic_store(tmp_path / "ds", [20, 13])
    demos = store.DemoStore(root)
    assert list(demos.episodes) == [0, 1]
    assert demos.lengths() == {0: 20, 1: 13}
    original = synthetic_episode(13, seed=1)
    for key, value in original.items():
        np.testing.assert_array_equal(demos.read(1, key), value, err_msg=key)
    arrays, starts = demos.load(["speed", "rgb"])
    assert starts.tolist() == [0, 20, 33]
    assert arrays["rgb"].shape == (33, 18, 32, 3)


def test_frames_are_chunked_so_a_window_reads_few_chunks(tmp_path):
    import zarr

    root = make_synthetic_store(tmp_path / "ds", [20])
    rgb = zarr.open_array(root / "episodes" / "ep_000000" / "rgb", mode="r")
    assert rgb.chunks == (FRAME_CHUNK, 18, 32, 3)
    assert rgb.compressors[0].cname.value == "zstd"
    window = store.DemoStore(root).read(0, "rgb", slice(9, 15))
    assert window[:, 0, 0, 0].tolist() == list(range(9, 15))


def test_card_counts_and_statistics(tmp_path):
    card = store.read_card(make_synthetic_store(tmp_path / "ds", [20, 13]))
    assert card["schema_version"] == SCHEMA_VERSION
    assert card["episodes"] == 2 and card["frames"] == 33
    assert card["seeds"] == [0, 1]
    assert 0.0 < card["label_stats"]["noise"] < 1.0
    assert set(card["label_stats"]["primitives"]) >= {"halt", "cut_in"}


def test_partial_episode_is_invisible_and_discarded(tmp_path):
    root = make_synthetic_store(tmp_path / "ds", [10])
    half = root / store.PARTIAL / "ep_000001.deadbeef"
    half.mkdir(parents=True)
    (half / "zarr.json").write_text("{}")
    assert list(store.DemoStore(root).episodes) == [0]
    other_shard = root / store.PARTIAL / "ep_000002.cafe"
    other_shard.mkdir()
    assert store.discard_partials(root, shard=1, num_shards=2) == ["ep_000001.deadbeef"]
    assert other_shard.exists()


def test_other_identity_is_refused(tmp_path):
    root = make_synthetic_store(tmp_path / "ds", [10])
    with pytest.raises(store.DatasetError, match="different sim"):
        store.create_store(
            root, {"sim": {"other": 1}, "base_seed": 0, "annotators": None, "max_frames": None}
        )


def test_bad_episode_is_rejected_before_writing(tmp_path):
    root = make_synthetic_store(tmp_path / "ds", [10])
    arrays = synthetic_episode(10)
    arrays["controls"] = arrays["controls"][:, :2]
    with pytest.raises(ValueError, match="'controls' has shape"):
        store.write_episode(root, 1, arrays, {"seed": 1})
    assert not (root / "episodes" / "ep_000001").exists()


def test_missing_dataset_names_the_folder(tmp_path):
    with pytest.raises(store.DatasetError, match=r"no dataset at .*nowhere"):
        store.DemoStore(tmp_path / "nowhere")


def test_empty_dataset_is_an_error(tmp_path):
    root = tmp_path / "ds"
    store.create_store(root, {"sim": {}, "base_seed": 0, "annotators": None, "max_frames": None})
    with pytest.raises(store.DatasetError, match="holds no complete episode"):
        store.DemoStore(root)


def test_wrong_schema_version_names_the_card(tmp_path):
    root = make_synthetic_store(tmp_path / "ds", [10])
    card = json.loads((root / "card.json").read_text())
    (root / "card.json").write_text(json.dumps({**card, "schema_version": 0}))
    with pytest.raises(store.DatasetError, match=r"card\.json has schema version 0"):
        store.DemoStore(root)


def test_corrupt_chunk_names_the_chunk_file(tmp_path):
    root = make_synthetic_store(tmp_path / "ds", [20])
    chunk = root / "episodes" / "ep_000000" / "rgb" / "c" / "1" / "0" / "0" / "0"
    chunk.write_bytes(chunk.read_bytes()[: len(chunk.read_bytes()) // 2])
    with pytest.raises(store.DatasetError, match=r"rgb/c/1/0/0/0: chunk is corrupt or truncated"):
        store.DemoStore(root).read(0, "rgb")


def test_missing_chunk_names_the_chunk_file(tmp_path):
    root = make_synthetic_store(tmp_path / "ds", [20])
    (root / "episodes" / "ep_000000" / "noise" / "c" / "0").unlink()
    with pytest.raises(store.DatasetError, match=r"noise/c/0: chunk file is missing"):
        store.DemoStore(root).load(["noise"])


def test_merge_combines_shard_folders_and_refuses_foreign_ones(tmp_path):
    from mtlfd.cli.dataset import merge

    first = make_synthetic_store(tmp_path / "s0", [10])
    second = tmp_path / "s1"
    store.create_store(
        second, {"sim": {"synthetic": True}, "base_seed": 0, "annotators": None, "max_frames": None}
    )
    store.write_episode(second, 1, synthetic_episode(12, seed=1), {"seed": 1})
    card = merge(str(tmp_path / "all"), [str(first), str(second)])
    assert card["episodes"] == 2 and card["frames"] == 22
    np.testing.assert_array_equal(
        store.DemoStore(tmp_path / "all").read(1, "rgb"), synthetic_episode(12)["rgb"]
    )
    foreign = tmp_path / "foreign"
    store.create_store(foreign, {"sim": {"other": 1}, "base_seed": 0, "annotators": None, "max_frames": None})
    with pytest.raises(store.DatasetError, match="different sim"):
        merge(str(tmp_path / "all"), [str(first), str(foreign)])
