"""``mtlfd-evaluate`` / ``mtlfd-report`` as Hydra composes them: configs, end-to-end runs, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import MissingConfigException
from omegaconf import OmegaConf

from mtlfd.cli.report import report
from mtlfd.eval.evaluate import evaluate
from mtlfd.eval.report import ReportError
from mtlfd.paths import config_dir
from mtlfd.plugins import load_builtins
from mtlfd.registries import SUITES

load_builtins()  # before conftest snapshots the registries (see tests/test_eval_runner.py)

SUITE_FILES = sorted((config_dir() / "suite").glob("*.yaml"))
# the town suite cut down to three short episodes: straight routes, no traffic, 3 seeds
SMALL = ["suite=town", "suite.cells=[[straight,empty]]", "~suite.towns.heldout", "suite.episodes=1"]


def _compose(*overrides: str):
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose("evaluate", overrides=list(overrides), return_hydra_config=False)


@pytest.mark.parametrize("file", SUITE_FILES, ids=lambda p: p.stem)
def test_every_suite_option_composes_and_builds(file: Path) -> None:
    cfg = _compose(f"suite={file.stem}")
    assert cfg.suite.type == file.stem and file.stem in SUITES  # option file name = registry key
    suite = SUITES.build(OmegaConf.to_container(cfg.suite), sim=OmegaConf.to_container(cfg.sim))
    assert len({e.seed for e in suite.episodes}) >= 3  # a confidence interval needs >= 3 seeds
    assert {"train", "heldout"} <= {e.town for e in suite.episodes}  # town_full adds a second layout


def test_suite_picks_its_sim_config() -> None:
    assert _compose("suite=tiny").sim.town.nx == 3
    assert _compose("suite=town").sim.town.nx == 5


def test_evaluate_expert_end_to_end(tmp_path: Path) -> None:
    cfg = _compose(*SMALL, "workers=1", "progress=false", f"out_dir={tmp_path}")
    results = evaluate(cfg)
    assert results["aggregate"][-1]["n_episodes"] == 3
    saved = json.loads(results["paths"]["json"].read_text())
    assert saved["policy"] == "expert" and len(saved["episodes"]) == 3
    assert "| straight | empty | train | 3 | 3 |" in results["paths"]["markdown"].read_text()


def test_evaluate_errors_before_any_episode(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        evaluate(_compose(*SMALL, f"checkpoint={tmp_path / 'missing.ckpt'}", f"out_dir={tmp_path}"))
    with pytest.raises(ValueError, match="workers must be >= 1"):
        evaluate(_compose(*SMALL, "workers=0", f"out_dir={tmp_path}"))
    with pytest.raises(ValueError, match="policy must be 'expert'"):
        evaluate(_compose(*SMALL, "policy=robot", f"out_dir={tmp_path}"))
    assert not list(tmp_path.iterdir())  # nothing written


def test_unknown_suite_is_one_clear_error_listing_the_suites() -> None:
    with pytest.raises(MissingConfigException, match=r"suite/nope(.|\n)*nocrash(.|\n)*tiny(.|\n)*town"):
        _compose("suite=nope")


def test_report_needs_a_folder(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="multirun=PATH"):
        report({"multirun": None})
    with pytest.raises(ReportError, match="does not exist"):
        report({"multirun": str(tmp_path / "nope")})


def test_a_partial_evaluation_does_not_replace_the_runs_whole_score(tmp_path: Path) -> None:
    from mtlfd.eval.evaluate import covers

    previous = tmp_path / "closed_loop.json"
    assert covers({"episodes": [{"id": "a"}]}, previous)  # nothing to keep
    previous.write_text(json.dumps({"episodes": [{"id": "a"}, {"id": "b"}]}))
    assert not covers({"episodes": [{"id": "a"}]}, previous)  # e.g. a one-episode video run
    assert covers({"episodes": [{"id": "b"}, {"id": "a"}, {"id": "c"}]}, previous)  # the suite again, or more
