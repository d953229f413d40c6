"""Generation from the real simulator: resume after SIGKILL, shards, workers, the CLI, the card."""

from __future__ import annotations

import itertools
import random
import signal
import subprocess
import time

import numpy as np
import pytest
from fixtures_data import REAL_EPISODES, REAL_MAX_FRAMES, generate_cmd, real_dataset_path, tiny_sim_cfg

from mtlfd.data import store
from mtlfd.data.generate import Plan, ensure_dataset, generate
from mtlfd.data.schema import ARRAYS
from mtlfd.plugins import load_builtins
from mtlfd.registry import RegistryError

load_builtins("sim")  # before conftest's registry snapshot, so the built-ins survive every test


@pytest.fixture(scope="session")
def real_dataset(tmp_path_factory):
    return real_dataset_path(tmp_path_factory)


def read_everything(root) -> store.DemoStore:
    """Opens the dataset and decodes every array of every episode (raises on any damage)."""
    demos = store.DemoStore(root)
    for index in demos.episodes:
        for key in ARRAYS:
            demos.read(index, key)
    return demos


def test_real_dataset_is_complete_and_labelled(real_dataset):
    demos = read_everything(real_dataset)
    assert sorted(demos.episodes) == list(range(REAL_EPISODES))
    card = demos.card
    assert card["episodes"] == REAL_EPISODES and card["finished"]
    assert [card["seeds"][i] for i in range(REAL_EPISODES)] == list(range(REAL_EPISODES))
    assert all(0 < n <= REAL_MAX_FRAMES for n in demos.lengths().values())
    rate = demos.attrs(0)["frame_rate_hz"]
    assert 1.0 < rate < 30.0
    prims = demos.read(0, "primitives")
    assert prims.any(axis=1).all(), "every frame has at least one primitive"
    assert (demos.read(0, "rgb").std(axis=(1, 2, 3)) > 1.0).all(), "blank camera frames"


def _kill_when_busy(cmd: list[str], root, delay: float) -> tuple[bool, int]:
    """Starts the generator, waits until it is writing (a partial episode or a new episode appears),
    then SIGKILLs it after ``delay`` seconds (0 = mid-write, more = mid-simulation of a later episode).

    Returns:
        ``(killed, partials)``: False if it finished first; partial episodes left behind by the kill.
    """
    before = set(store.complete_episodes(root))
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        partial = root / store.PARTIAL
        if (partial.is_dir() and any(partial.iterdir())) or set(store.complete_episodes(root)) - before:
            break
        time.sleep(0.005)
    time.sleep(delay)
    if proc.poll() is not None:
        return False, 0
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return True, len(list((root / store.PARTIAL).iterdir()))


@pytest.mark.parametrize("target_kills", [1, pytest.param(5, marks=pytest.mark.slow)])
def test_resume_after_sigkill_keeps_finished_episodes_and_reaches_the_target(tmp_path, target_kills):
    """Each kill is a fresh ``mtlfd-generate`` process (~5 s of imports each, hence 5 kills = slow)."""
    root = tmp_path / "killed"
    episodes = 2 * target_kills
    cmd = generate_cmd(root, episodes=episodes, max_frames=8)
    rng, kills, partials, history = random.Random(7), 0, 0, []
    while kills < target_kills:
        killed, left = _kill_when_busy(cmd, root, 0.0 if kills % 2 == 0 else rng.uniform(0.0, 1.5))
        if not killed:
            break
        kills, partials = kills + 1, partials + (left > 0)
        done = store.complete_episodes(root)
        history.append(set(read_everything(root).episodes) if done else set())  # readable after every kill
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    demos = read_everything(root)
    assert kills == target_kills, f"the generator finished before it could be killed {target_kills} times"
    if target_kills >= 5:  # three kills aimed at a write: at least one must have left a partial behind
        assert partials >= 1, "no kill landed mid-write; the partial-episode path went untested"
    assert sorted(demos.episodes) == list(range(episodes))
    assert not list((root / store.PARTIAL).iterdir()), "a partial episode survived"
    for before, after in itertools.pairwise([*history, set(demos.episodes)]):
        assert before <= after, "a finished episode was lost by a restart"


def test_shards_write_disjoint_seeds_into_one_folder(tmp_path):
    root = tmp_path / "sharded"
    cfg = tiny_sim_cfg()
    for shard in (1, 0):
        generate(root, cfg, Plan(episodes=4, max_frames=8, shard=shard, num_shards=2), progress=False)
    demos = read_everything(root)
    assert sorted(demos.episodes) == [0, 1, 2, 3]
    assert [demos.attrs(i)["seed"] for i in range(4)] == [0, 1, 2, 3]


def test_same_seed_same_episode(tmp_path, real_dataset):
    generate(tmp_path / "again", tiny_sim_cfg(), Plan(episodes=1, max_frames=REAL_MAX_FRAMES), progress=False)
    first, again = store.DemoStore(real_dataset), store.DemoStore(tmp_path / "again")
    for key in ("rgb", "controls", "affordances", "primitives"):
        np.testing.assert_array_equal(first.read(0, key), again.read(0, key), err_msg=key)


def test_ensure_dataset_generates_once(tmp_path):
    data_cfg = {"path": str(tmp_path / "ensured"), "generate": {"episodes": 1, "max_frames": 6}}
    root = ensure_dataset(data_cfg, tiny_sim_cfg(), progress=False)
    stamp = (root / "card.json").stat().st_mtime_ns
    assert ensure_dataset(data_cfg, tiny_sim_cfg(), progress=False) == root
    assert (root / "card.json").stat().st_mtime_ns == stamp, "a finished dataset was regenerated"


def test_bad_plans_fail_before_simulating(tmp_path):
    with pytest.raises(ValueError, match="give a generation target"):
        Plan()
    with pytest.raises(ValueError, match="shard must be in"):
        Plan(episodes=2, shard=2, num_shards=2)
    with pytest.raises(ValueError, match="workers must be >= 1"):
        Plan(episodes=2, workers=0)
    with pytest.raises(RegistryError, match="unknown annotator 'nope'"):
        generate(tmp_path / "x", tiny_sim_cfg(), Plan(episodes=1), annotators={"nope": {}}, progress=False)
    with pytest.raises(ValueError, match="n_vehicles must be non-negative"):
        generate(tmp_path / "x", {**tiny_sim_cfg(), "n_vehicles": -1}, Plan(episodes=1), progress=False)
    assert not (tmp_path / "x").exists(), "a bad config must fail before the dataset folder is made"


@pytest.mark.slow
def test_two_workers_make_the_same_dataset_as_one(tmp_path, real_dataset):
    generate(
        tmp_path / "pool",
        tiny_sim_cfg(),
        Plan(episodes=REAL_EPISODES, max_frames=REAL_MAX_FRAMES, workers=2),
        progress=False,
    )
    one, two = store.DemoStore(real_dataset), store.DemoStore(tmp_path / "pool")
    assert one.lengths() == two.lengths()
    np.testing.assert_array_equal(one.read(2, "controls"), two.read(2, "controls"))


def test_cli_info_and_show(real_dataset, tmp_path, capsys):
    from mtlfd.cli.dataset import main

    main(["info", str(real_dataset)])
    out = capsys.readouterr().out
    assert "label statistics" in out and "vehicle_ahead" in out
    main(["show", str(real_dataset), "--out", str(tmp_path / "pics"), "--count", "4"])
    assert (tmp_path / "pics" / "strip.png").stat().st_size > 10_000
    assert (tmp_path / "pics" / "histograms.png").stat().st_size > 10_000
    with pytest.raises(SystemExit, match=r"^2$"):  # a user error: one sentence, exit code 2
        main(["info", str(tmp_path / "missing")])
    assert "mtlfd-dataset: no dataset at" in capsys.readouterr().err
