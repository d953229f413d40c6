"""Every worked example of docs/plugins.md, written out of the page, works by name (issue #11).

The page's ``title="path"`` blocks are written into a temporary plugin folder (``MTLFD_PLUGIN_DIRS``)
by the helper of ``tests/test_plugins.py``, and each component is used the way its contract says:
the model parts (encoder, fusion, heads, loss preset, augmentation) train two steps on a tiny-town
dataset made with the expert and the annotator, the sensor renders in the env, and the suite is
evaluated. The slow test does the same through the console scripts, in fresh interpreters.
"""

from __future__ import annotations

import inspect
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from fixtures_data import SIM_OVERRIDES, tiny_sim_cfg
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from test_plugins import DOC, _write_tutorial

from mtlfd import plugins
from mtlfd.paths import REPO_ROOT, config_dir
from mtlfd.plugins import load_all
from mtlfd.registries import (
    ANNOTATORS,
    AUGMENTATIONS,
    AUX_PRESETS,
    CONFIG_GROUPS,
    ENCODERS,
    EXPERTS,
    FUSIONS,
    HEADS,
    SENSORS,
    SUITES,
)
from mtlfd.sim.expert import EXPERT_VERSION

#: plugin folder of each worked example -> (its registry, its key, the contract's heading).
EXAMPLES = {
    "pooled_mlp": (ENCODERS, "pooled_mlp", "Encoder"),
    "film": (FUSIONS, "film", "Fusion"),
    "residual_mlp": (HEADS, "residual_mlp", "Head"),
    "scaled": (AUX_PRESETS, "scaled", "Aux (loss) preset"),
    "cutout": (AUGMENTATIONS, "cutout", "Augmentation"),
    "cautious": (EXPERTS, "cautious", "Expert"),
    "grey_camera": (SENSORS, "grey_camera", "Sensor"),
    "harsh_brake": (ANNOTATORS, "harsh_brake", "Annotator"),
    "straight_only": (SUITES, "straight_only", "Benchmark suite"),
}
MAX_SPEED = 4.0  # m/s, the cautious expert's cap in the dataset below
FRAMES = 30


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory: pytest.TempPathFactory):
    """The page's examples in a plugin folder, loaded in this process (and unloaded afterwards)."""
    root = tmp_path_factory.mktemp("doc_plugins")
    _write_tutorial(root)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MTLFD_PLUGIN_DIRS", str(root))
        load_all()
        yield root
    repo = ConfigStore.instance().repo
    for name, (registry, key, _) in EXAMPLES.items():
        registry.unregister(key)
        plugins._loaded.pop(name, None)
        sys.modules.pop(f"mtlfd_plugin_{name}", None)
        for option in (root / name / "conf").glob("*/*.yaml"):
            repo.get(option.parent.name, {}).pop(option.name, None)


def _compose(config: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config, overrides=overrides)


@pytest.fixture(scope="module")
def demos(plugin_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny-town episode driven by the ``cautious`` expert and labelled by ``harsh_brake``, made
    by the generation task exactly as ``mtlfd-generate`` runs it (noise off: the speed cap is crisp)."""
    from mtlfd.cli.generate import task

    root = tmp_path_factory.mktemp("cautious") / "demos"
    cfg = _compose("generate", [
        *SIM_OVERRIDES, "sim.expert.type=cautious", f"+sim.expert.max_speed={MAX_SPEED}",
        "sim.noise.enabled=false", "+data.generate.annotators.harsh_brake={brake: 0.3, min_s: 0.3}",
        f"path={root}", "episodes=1", "frames=null", f"max_frames={FRAMES}", "progress=false",
    ])  # fmt: skip
    task(cfg)
    return root


def test_the_page_has_a_contract_and_a_worked_example_per_extension_point(plugin_dir: Path) -> None:
    text = DOC.read_text()
    contract = text.split("## The contract of every extension point", 1)[1].split("\n## ", 1)[0]
    sections = dict(re.findall(r"\n### ([^\n]+)\n(.*?)(?=\n### |\Z)", contract, flags=re.S))
    for name, (registry, key, heading) in EXAMPLES.items():
        section = sections[heading]
        assert f"**Registry** `{next(k for k, v in _registries().items() if v is registry)}`" in section
        assert all(f"**{part}" in section for part in ("Constructor", "Call", "Returns")), heading
        assert f"`{key}`" in text and (plugin_dir / name / "__init__.py").is_file(), name
        # registered by the plugin written from the page, under the name the page gives
        assert inspect.getmodule(registry.get(key)).__name__ == f"mtlfd_plugin_{name}"
    for option in plugin_dir.glob("*/conf/*/*.yaml"):
        group = option.parent.name
        assert group in CONFIG_GROUPS and yaml.safe_load(option.read_text())["type"] == option.stem
        assert ConfigStore.instance().load(f"{group}/{option.name}").node["type"] == option.stem


def _registries() -> dict[str, object]:
    from mtlfd import registries

    return {k: v for k, v in vars(registries).items() if k.isupper() and hasattr(v, "build")}


def test_film_fusion_starts_as_the_identity_and_learns_from_the_measurements(plugin_dir: Path) -> None:
    fusion = FUSIONS.build(
        {"type": "film", "embed_dim": 8, "hidden": 16},
        feature_dim=32, num_commands=4, num_affordances=26, num_primitives=8,
    )  # fmt: skip
    assert fusion.obs_dim == fusion.control_dim == 32
    feature = torch.rand(5, 32)
    obs, weights = fusion.observe(feature, torch.rand(5, 1) * 0.6, torch.randint(0, 4, (5,)))
    control, aux_weights = fusion.auxiliary(obs, torch.rand(5, 26), torch.randn(5, 8))
    assert weights == aux_weights == {} and torch.equal(obs, feature) and torch.equal(control, feature)
    control.sum().backward()
    assert fusion.by_measurements[-1].weight.grad.abs().sum() > 0  # the zero layer gets a gradient


def test_residual_mlp_head_bounds_the_controls(plugin_dir: Path) -> None:
    head = HEADS.build({"type": "residual_mlp", "hidden": [16, 8], "bound": True}, in_dim=12, out_dim=3)
    out = head(torch.randn(64, 12) * 10)
    assert out.shape == (64, 3) and out[:, 0].abs().max() <= 1 and (out[:, 1:] >= 0).all()
    assert (out[:, 1:] <= 1).all()
    unbounded = HEADS.build("residual_mlp", in_dim=12, out_dim=13)  # e.g. model.heads.affordances
    assert unbounded(torch.randn(64, 12)).shape == (64, 13)
    with pytest.raises(ValueError, match="squashes 3 controls, not 13"):
        HEADS.build({"type": "residual_mlp", "bound": True}, in_dim=12, out_dim=13)


def test_scaled_preset_is_the_paper_weights_times_one_factor(plugin_dir: Path) -> None:
    from mtlfd.training.losses import LossWeights, build_weights

    cfg = _compose("train", ["aux=scaled", "aux.scale=2.0"])
    assert dict(cfg.aux) == {"type": "scaled", "scale": 2.0, "gamma": 1e-5, "speed": 0.0, "l2": "all"}
    assert build_weights(dict(cfg.aux)) == LossWeights(0.2, 0.4, 1e-5, 0.2, 0.0, "all")
    assert build_weights("scaled") == build_weights("full")
    with pytest.raises(ValueError, match=r"alpha=-0\.1 must be >= 0"):
        build_weights({"type": "scaled", "scale": -1.0})


def test_cutout_blanks_one_rectangle_per_window_in_all_its_frames(plugin_dir: Path) -> None:
    from mtlfd.data.augment import BatchAugment

    frames = torch.ones(6, 4, 3, 36, 64)
    out = BatchAugment({"cutout": {"p": 1.0, "size": [0.25, 0.25]}}, seed=3)(frames)
    holes = out == 0
    assert torch.equal(holes, holes[:, :1].expand_as(holes))  # the same place in every frame
    assert (holes[:, 0, 0].flatten(1).sum(1) == 9 * 16).all()  # ceil(0.25 * 36) x ceil(0.25 * 64)
    assert len({tuple(h.nonzero()[0].tolist()) for h in holes[:, 0, 0]}) > 1  # drawn per window
    again = BatchAugment({"cutout": {"p": 1.0, "size": [0.25, 0.25]}}, seed=3)(frames)
    assert torch.equal(out, again) and (frames == 1).all()  # seeded; BatchAugment copied the batch
    assert torch.equal(BatchAugment({"cutout": {"p": 0.0}})(frames), frames)


def test_harsh_brake_labels_sustained_hard_brakes_only(plugin_dir: Path) -> None:
    from mtlfd.data.annotators import build_annotators

    brake = np.array([0, 0.6, 0.6, 0.6, 0, 0.9, 0, 0.5, 0.5, 0.5, 0.5, 0.49], np.float32)
    controls = np.zeros((len(brake), 3), np.float32)
    controls[:, 2] = brake
    annotators = build_annotators({"primitives": {}, "harsh_brake": {"brake": 0.5, "min_s": 0.5}})
    label = annotators["harsh_brake"]
    assert label.key == "harsh_brake" and label.inputs == ("controls",)
    out = label({"controls": controls}, fps=6.0)  # 0.5 s = 3 frames
    assert out.dtype == bool and out.tolist() == [0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 0]


def test_cautious_expert_and_harsh_brake_make_a_dataset(demos: Path) -> None:
    from mtlfd.data.store import DemoStore, read_card

    card = read_card(demos)
    assert card["sim"]["expert"] == {
        "type": "cautious",
        "version": EXPERT_VERSION,
        "overtake": True,
        "max_speed": MAX_SPEED,
    }
    assert card["annotators"] == {"primitives": {}, "harsh_brake": {"brake": 0.3, "min_s": 0.3}}
    store = DemoStore(demos)
    (index,) = store.lengths()
    controls, label = store.read(index, "controls"), store.read(index, "harsh_brake")
    assert label.shape == (FRAMES,) and label.dtype == bool
    expected = ANNOTATORS.build({"type": "harsh_brake", "brake": 0.3, "min_s": 0.3})(
        {"controls": controls}, 6.0
    )
    assert np.array_equal(label, expected)
    speed = store.read(index, "speed")
    assert speed.max() <= MAX_SPEED + 0.05 and speed.max() > 0.8 * MAX_SPEED  # capped, not stopped


def test_cautious_expert_drives_slower_than_the_rule_based_one(plugin_dir: Path) -> None:
    from mtlfd.sim.rollout import Demonstrator

    sim = {**tiny_sim_cfg(), "render": False, "noise": {"enabled": False}}
    top = {}
    for expert in ({"type": "rule_based"}, {"type": "cautious", "max_speed": 3.0, "headway_s": 2.5}):
        run = Demonstrator({**sim, "expert": expert}, seed=4, max_frames=FRAMES)
        top[expert["type"]] = max(record.speed for record in run)
        assert (
            type(run.expert).__name__
            == {"rule_based": "RuleBasedExpert", "cautious": "CautiousExpert"}[expert["type"]]
        )
    assert top["cautious"] <= 3.05 and top["rule_based"] > 4.5


def test_grey_camera_renders_in_the_env(plugin_dir: Path) -> None:
    from mtlfd.sim.env import TownEnv

    sim = tiny_sim_cfg()
    camera = {"width": 64, "height": 36, "fov_deg": 100.0}
    sim["sensors"] = {
        **sim["sensors"],
        "grey": {"type": "grey_camera", **camera},
        "bright": {"type": "grey_camera", "gamma": 0.5, **camera},
    }
    env = TownEnv(sim, observe=["rgb", "grey"])
    assert env.observation_space["grey"].shape == (36, 64, 3)
    obs, _ = env.reset(seed=2)
    grey, rgb = obs["grey"], obs["rgb"].astype(np.float32)
    assert grey.shape == (36, 64, 3) and grey.dtype == np.uint8 and env.sensors["grey"].shape == (36, 64, 3)
    assert (grey == grey[..., :1]).all() and not (rgb == rgb[..., :1]).all()  # grey, from a colour view
    luma = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
    assert np.abs(grey[..., 0] - luma).max() <= 1.0  # the same view as the colour camera, as luma
    bright = env.render_sensor("bright")  # not observed, rendered on request
    assert bright.shape == (36, 64, 3) and bright.mean() > grey.mean()


def test_straight_only_suite_is_built_and_evaluated(plugin_dir: Path, tmp_path: Path) -> None:
    from mtlfd.eval.evaluate import evaluate
    from mtlfd.plain import to_plain

    cfg = _compose("evaluate", ["suite=straight_only"])
    assert cfg.sim.town.nx == 3  # the option's defaults list picked the tiny town
    suite = SUITES.build(to_plain(cfg.suite), sim=to_plain(cfg.sim))
    assert suite.name == "straight_only" and len(suite) == 2 * 2 * 3  # towns x traffic tiers x seeds
    assert {spec.task.name for spec in suite.episodes} == {"straight"}
    assert {(spec.town, spec.traffic) for spec in suite.episodes} == {
        (town, tier) for town in ("train", "heldout") for tier in ("empty", "dense")
    }
    cfg = _compose("evaluate", [
        "suite=straight_only", "suite.seeds=[0]", "~suite.towns.heldout", "~suite.traffic.dense",
        "expert={type: cautious, max_speed: 3.0}", "workers=1", "progress=false", f"out_dir={tmp_path}",
    ])  # fmt: skip
    results = evaluate(cfg)
    (row,) = results["episodes"]
    assert results["suite"] == "straight_only" and row["task"] == "straight" and row["traffic"] == "empty"
    assert 0.5 < row["avg_speed_ms"] <= 3.0  # the cautious expert drove
    assert json.loads(results["paths"]["json"].read_text())["episodes"][0]["id"] == row["id"]


def test_model_examples_train_two_steps_on_the_dataset(demos: Path, tmp_path: Path) -> None:
    from mtlfd.cli.train import preflight
    from mtlfd.data.datamodule import DemoDataModule
    from mtlfd.eval.policy import load_checkpoint
    from mtlfd.training.losses import build_weights
    from mtlfd.training.module import MTLfDModule
    from mtlfd.training.train import train

    cfg = _compose("train", [*MODEL_OVERRIDES, f"data.path={demos}", f"paths.output_dir={tmp_path}"])
    plain = preflight(cfg)  # what mtlfd-train checks first, the meta-device build included
    datamodule = DemoDataModule.from_cfg(plain["data"])
    (cutout,) = datamodule.augment.ops
    seen: list[torch.Tensor] = []

    def recording(frames: torch.Tensor, gen: torch.Generator | None = None) -> torch.Tensor:
        seen.append(cutout(frames, gen).clone())
        return seen[-1]

    datamodule.augment.ops = [recording]
    result = train(cfg, datamodule=datamodule)
    assert result["global_step"] == 2 and len(seen) == 2  # two training batches, each cut out
    for batch in seen:
        holes = (batch == 0).all(dim=2)  # (B, T, H, W)
        assert (
            torch.equal(holes, holes[:, :1].expand_as(holes))
            and (holes.flatten(1).float().mean(1) >= 0.04).all()
        )
    hparams = load_checkpoint(result["last_checkpoint"])["hyper_parameters"]
    model = hparams["model"]
    assert model["encoder"] == {"type": "pooled_mlp", "grid": 2, "out_dim": 32, "in_channels": None}
    assert model["fusion"] == {"type": "film", "embed_dim": 32, "hidden": 16}
    assert model["heads"]["controls"] == {
        "type": "residual_mlp",
        "hidden": [32, 32],
        "dropout": 0.0,
        "bound": True,
    }
    assert build_weights(hparams["loss"]).alpha == pytest.approx(0.2)
    module = MTLfDModule.load_from_checkpoint(result["last_checkpoint"])  # rebuilt from the plugins
    net = module.net
    assert [type(m).__name__ for m in (net.encoder, net.fusion, net.control_head, net.affordance_head)] == [
        "PooledMLP", "FiLMFusion", "ResidualMLPHead", "ResidualMLPHead"
    ]  # fmt: skip
    assert net.fusion.by_auxiliary[-1].weight.abs().sum() > 0  # trained away from its zero start
    out = net(torch.rand(3, 2, 3, 36, 64), torch.tensor([0.0, 3.0, 9.0]), torch.tensor([0, 1, 3]))
    assert out["controls"].shape == (3, 3) and out["attention"] == {}
    assert (
        out["controls"][:, 0].abs().max() <= 1
        and ((out["controls"][:, 1:] >= 0) & (out["controls"][:, 1:] <= 1)).all()
    )


#: Every model example of the page in one small run (2 frames per window, 2 optimiser steps).
MODEL_OVERRIDES = [
    "encoder=pooled_mlp", "encoder.grid=2", "encoder.out_dim=32",
    "fusion=film", "fusion.hidden=16", "model.feature_dim=32",
    "model.heads.controls.type=residual_mlp", "+model.heads.controls.bound=true",
    "model.heads.controls.hidden=[32,32]",
    "model.heads.affordances.type=residual_mlp", "model.heads.affordances.hidden=[32]",
    "aux=scaled", "aux.scale=2.0",
    "~data.augment", "+data.augment={cutout: {p: 1.0, size: [0.2, 0.4]}}",
    "data.generate=null", "data.history=2", "data.batch_size=4", "data.val_fraction=0.25",
    "trainer=cpu", "trainer.max_steps=2", "trainer.val_check_interval=2", "trainer.log_every_n_steps=1",
    "trainer.enable_progress_bar=false",
]  # fmt: skip


@pytest.mark.slow
def test_the_examples_work_from_the_console_scripts(plugin_dir: Path, tmp_path: Path) -> None:
    # fresh interpreters, as a user runs them: generate with the expert, the annotator and the grey
    # camera as `rgb`; train every model example on it; evaluate the checkpoint on the suite
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MTLFD_PLUGIN_DIRS": str(plugin_dir)}

    def run(*argv: str) -> subprocess.CompletedProcess:
        done = subprocess.run(
            [sys.executable, *argv], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return done

    data = tmp_path / "grey_demos"
    run("-m", "mtlfd.cli.generate", f"path={data}", "sim=tiny",
        "++sim.sensors.rgb={type: grey_camera, width: 64, height: 36, fov_deg: 100.0}",
        "sim.expert.type=cautious", f"+sim.expert.max_speed={MAX_SPEED}",
        "+data.generate.annotators.harsh_brake={}", "episodes=1", "frames=null", "max_frames=20",
        "progress=false", f"hydra.run.dir={tmp_path}/generate")  # fmt: skip
    from mtlfd.data.store import DemoStore, read_card

    store = DemoStore(data)
    (index,) = store.lengths()
    rgb = store.read(index, "rgb")
    assert rgb.shape == (20, 36, 64, 3) and (rgb == rgb[..., :1]).all()  # recorded by the grey camera
    assert store.read(index, "harsh_brake").shape == (20,)
    assert read_card(data)["sim"]["expert"]["type"] == "cautious"

    run(str(REPO_ROOT / "train.py"), *MODEL_OVERRIDES, f"data.path={data}", f"hydra.run.dir={tmp_path}/run")
    ckpt = tmp_path / "run" / "checkpoints" / "last.ckpt"
    model = torch.load(ckpt, map_location="cpu", weights_only=True)["hyper_parameters"]["model"]
    assert (model["encoder"]["type"], model["fusion"]["type"]) == ("pooled_mlp", "film")

    run("-m", "mtlfd.cli.evaluate", f"checkpoint={ckpt}", "suite=straight_only", "suite.seeds=[0]",
        "~suite.towns.heldout", "~suite.traffic.dense", "sim.stuck_s=3", "workers=1", "progress=false",
        f"hydra.run.dir={tmp_path}/eval")  # fmt: skip
    results = json.loads((tmp_path / "eval" / "closed_loop.json").read_text())
    assert results["suite"] == "straight_only" and [r["task"] for r in results["episodes"]] == ["straight"]
