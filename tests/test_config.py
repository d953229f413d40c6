"""Every config option composes and validates; bad input fails before any work with one sentence."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import MissingConfigException
from omegaconf import OmegaConf

from mtlfd.paths import REPO_ROOT, config_dir
from mtlfd.registries import CONFIG_GROUPS
from mtlfd.training.train import load_components, validate_config

load_components()
GROUPS = ("encoder", "fusion", "aux", "trainer", "logger", "callbacks", "experiment", "debug", "data", "sim")


@pytest.fixture()
def hydra_ctx():
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        yield GlobalHydra.instance().config_loader()


def _compose(*overrides: str, hydra: bool = False):
    return compose(
        "train", overrides=["paths.output_dir=/tmp/mtlfd-compose", *overrides], return_hydra_config=hydra
    )


def _options(loader, group: str) -> list[str]:
    return loader.get_group_options(group)


def test_defaults_are_the_paper_model(hydra_ctx) -> None:
    cfg = OmegaConf.to_container(_compose(), resolve=True)
    assert cfg["model"]["encoder"]["type"] == "resnet50" and cfg["model"]["fusion"]["type"] == "attention"
    assert cfg["aux"] == {
        "type": "full", "alpha": 0.1, "beta": 0.2, "gamma": 1e-5, "presence": 0.1, "speed": 0.0, "l2": "all",
        "control": "mse",
    }  # fmt: skip
    assert cfg["model"]["history"] == cfg["data"]["history"] == 6
    assert cfg["optimizer"] == {
        "_target_": "torch.optim.Adam", "lr": 3e-4, "betas": [0.9, 0.999], "weight_decay": 0.0, "fused": True
    }  # fmt: skip
    assert cfg["scheduler"] == {
        "_target_": "torch.optim.lr_scheduler.StepLR",
        "step_size": 10000,
        "gamma": 0.5,
    }


#: Options that only validate beside another setting: the focus camera's encoder needs its camera.
NEEDS: dict[str, tuple[str, ...]] = {"encoder=split_views": ("sim.sensors.rgb.type=focus_camera",)}


def test_every_option_of_every_group_composes_and_validates(hydra_ctx) -> None:
    checked = 0
    for group in GROUPS:
        options = _options(hydra_ctx, group)
        assert options, f"config group {group} is empty"
        for option in options:
            cfg = _compose(f"{group}={option}", *NEEDS.get(f"{group}={option}", ()))
            validate_config(cfg, with_data=False)
            checked += 1
    assert checked >= 20


@pytest.mark.parametrize("group", sorted(set(CONFIG_GROUPS) - {"suite"}))
def test_option_name_equals_registry_key(hydra_ctx, group: str) -> None:
    registry = CONFIG_GROUPS[group]
    for option in _options(hydra_ctx, group):
        assert _compose(f"{group}={option}")[group]["type"] == option
        assert option in registry


def test_launchers_compose(hydra_ctx) -> None:
    joblib = _compose("hydra/launcher=joblib", hydra=True).hydra.launcher
    assert "joblib" in joblib._target_.lower()
    slurm = _compose("hydra/launcher=slurm", hydra=True).hydra.launcher
    assert "submitit" in slurm._target_.lower() and slurm.timeout_min == 720
    sweep = _compose("experiment=ablation", hydra=True).hydra.sweeper.params
    assert dict(sweep) == {"fusion": "attention,concat", "aux": "full,none", "seed": "0,1,2"}


def test_unknown_group_option_lists_the_valid_ones(hydra_ctx) -> None:
    with pytest.raises(MissingConfigException, match="fusion/nope") as err:
        _compose("fusion=nope")
    assert "attention" in str(err.value.options) and "concat" in str(err.value.options)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["fusion.type=nope"], "unknown fusion 'nope'; valid names: attention, concat"),
        (["aux.alpha=-0.1"], "loss weight alpha=-0.1 must be >= 0"),
        (["data.history=4", "encoder.in_channels=18"], "in_channels=18 does not match history=4"),
        (["optimizer.lr=0"], "optimizer.lr must be > 0"),
        (["model.history=4"], "model.history=4 does not match data.history=6"),
    ],
)
def test_bad_values_fail_in_validation(hydra_ctx, overrides: list[str], message: str) -> None:
    with pytest.raises((KeyError, ValueError), match=message):
        validate_config(_compose(*overrides), with_data=False)


def test_missing_dataset_without_generation_is_one_sentence(hydra_ctx, tmp_path) -> None:
    cfg = _compose(f"data.path={tmp_path / 'nowhere'}", "data.generate=null")
    with pytest.raises(FileNotFoundError, match="does not exist and generation is disabled"):
        validate_config(cfg)


def _train_py(*args: str, timeout: int = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO_ROOT / "train.py"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO_ROOT,
    )


def test_cli_prints_the_job_config() -> None:
    run = _train_py("--cfg", "job", "encoder=small_cnn", "fusion=concat")
    assert run.returncode == 0, run.stderr
    cfg = OmegaConf.create(run.stdout)
    assert cfg.encoder.type == "small_cnn" and cfg.fusion.type == "concat"


def test_cli_bad_input_is_one_line_before_any_work(tmp_path: Path) -> None:
    run = _train_py("encoder=small_cnn", "aux.alpha=-1", f"hydra.run.dir={tmp_path}/run")
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == ["mtlfd-train: loss weight alpha=-1 must be >= 0"]
    assert not (tmp_path / "run" / "checkpoints").exists()
