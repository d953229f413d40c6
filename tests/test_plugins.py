"""Plugins: the shipped example works by name, and a plugin written from docs/plugins.md is picked up."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest
import torch

from mtlfd import plugins
from mtlfd.models import build_network
from mtlfd.paths import REPO_ROOT
from mtlfd.plugins import PluginError, load_plugins
from mtlfd.registries import FUSIONS
from mtlfd.registry import Registry, RegistryError
from mtlfd.training.train import load_components

DOC = REPO_ROOT / "docs" / "plugins.md"
OVERRIDES = ["encoder=pooled_mlp", "encoder.grid=2", "paths.output_dir=."]


def test_gated_example_plugin_trains_by_name() -> None:
    load_components()
    assert "gated" in FUSIONS
    net = build_network(
        {"history": 2, "encoder": {"type": "small_cnn"}, "fusion": {"type": "gated"}, "feature_dim": 32}
    )
    out = net(torch.rand(2, 2, 3, 32, 32), torch.tensor([1.0, 9.0]), torch.tensor([0, 1]))
    out["controls"].sum().backward()
    assert out["controls"].shape == (2, 3)
    assert net.fusion.obs_gate.weight.grad.abs().sum() > 0


def _write_tutorial(root: Path) -> list[str]:
    """Writes every ``title="path"`` code block of docs/plugins.md under ``root``."""
    blocks = re.findall(r'```\w+ title="([^"]+)"\n(.*?)```', DOC.read_text(), flags=re.S)
    for rel, text in blocks:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return [rel for rel, _ in blocks]


@pytest.fixture()
def tutorial_dir(tmp_path: Path) -> Path:
    written = _write_tutorial(tmp_path)
    assert "pooled_mlp/__init__.py" in written and "pooled_mlp/conf/encoder/pooled_mlp.yaml" in written
    return tmp_path


def _run(code: list[str], plugin_dir: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MTLFD_PLUGIN_DIRS": str(plugin_dir)}
    return subprocess.run(
        [sys.executable, *code], capture_output=True, text=True, env=env, cwd=plugin_dir, timeout=120
    )


def test_plugin_from_the_docs_is_picked_up_by_name(tutorial_dir: Path) -> None:
    # a fresh interpreter, as a user's: Hydra must find the option and the registry the encoder
    script = (
        "import torch\n"
        "from hydra import compose, initialize_config_dir\n"
        "from mtlfd.models import build_network\n"
        "from mtlfd.paths import config_dir\n"
        "from mtlfd.training.train import load_components, validate_config\n"
        "load_components()\n"
        "with initialize_config_dir(config_dir=str(config_dir()), version_base='1.3'):\n"
        f"    cfg = compose('train', overrides={OVERRIDES!r})\n"
        "model = validate_config(cfg, with_data=False)['model']\n"
        "net = build_network(model)\n"
        "out = net(torch.rand(2, 6, 3, 24, 24), torch.ones(2), torch.zeros(2, dtype=torch.long))\n"
        "out['controls'].sum().backward()\n"
        "print(model['encoder']['type'], type(net.encoder).__name__, net.encoder.out_dim)\n"
    )
    run = _run(["-c", script], tutorial_dir)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["pooled_mlp", "PooledMLP", "128"]


def test_plugin_name_clash_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "clash").mkdir()
    (tmp_path / "clash" / "__init__.py").write_text(
        "from mtlfd.registries import FUSIONS\nFUSIONS.register('attention', object)\n"
    )
    load_components()
    monkeypatch.setenv("MTLFD_PLUGIN_DIRS", str(tmp_path))
    said = r"fusion 'attention' is already registered \(by mtlfd.models.fusion.attention\)"
    with pytest.raises(
        PluginError, match=rf"^plugin .*/clash/__init__.py:2 failed to load: RegistryError: {said}"
    ):
        load_plugins()
    assert "clash" not in plugins._loaded and "mtlfd_plugin_clash" not in sys.modules  # nothing half-loaded


def test_a_plugin_loaded_before_the_builtins_cannot_take_their_names() -> None:
    reg = Registry("fusion")
    sys.modules.setdefault("mtlfd_plugin_clash", types.ModuleType("mtlfd_plugin_clash"))
    builtin = type("AttentionFusion", (), {"__module__": "mtlfd.models.fusion.attention"})
    said = r"^fusion 'attention' of mtlfd_plugin_clash takes the name of a built-in \(mtlfd.models.fusion"
    try:
        reg.register("attention", type("Attention", (), {"__module__": "mtlfd_plugin_clash"}))
        with pytest.raises(RegistryError, match=said + r".attention\); rename the plugin's fusion$"):
            reg.register("attention", builtin)
    finally:
        sys.modules.pop("mtlfd_plugin_clash", None)


def _plugin(root: Path, name: str, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / name / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / name / rel).write_text(text)
    return root


def test_a_broken_plugin_is_one_sentence_naming_its_file(tmp_path: Path, monkeypatch) -> None:
    _plugin(tmp_path, "broken", {"__init__.py": "import torch\n\nx = torch.nope\n"})
    monkeypatch.setenv("MTLFD_PLUGIN_DIRS", str(tmp_path))
    with pytest.raises(
        PluginError, match=r"^plugin .*/broken/__init__.py:3 failed to load: AttributeError: "
    ):
        load_plugins()


def test_option_file_name_must_equal_the_registry_key(tmp_path: Path, monkeypatch) -> None:
    _plugin(tmp_path, "misnamed", {
        "__init__.py": "from mtlfd.models.fusion.concat import ConcatFusion\n"
                       "from mtlfd.registries import FUSIONS\nFUSIONS.register('wide', ConcatFusion)\n",
        "conf/fusion/wide_concat.yaml": "type: wide\n",
    })  # fmt: skip
    load_components()
    monkeypatch.setenv("MTLFD_PLUGIN_DIRS", str(tmp_path))
    with pytest.raises(PluginError, match=r"wide_concat.yaml: option file name 'wide_concat' must equal its "
                       r"registry key, but it says type: wide; rename the file to wide.yaml"):  # fmt: skip
        load_plugins()


def test_an_option_naming_an_unregistered_key_is_refused(tmp_path: Path, monkeypatch) -> None:
    _plugin(tmp_path, "unregistered", {"__init__.py": "", "conf/encoder/ghost.yaml": "type: ghost\n"})
    load_components()
    monkeypatch.setenv("MTLFD_PLUGIN_DIRS", str(tmp_path))
    with pytest.raises(PluginError, match=r"ghost.yaml: type 'ghost' is not a registered encoder"):
        load_plugins()


def test_a_global_package_suite_option_is_written_like_the_builtins(tmp_path: Path, monkeypatch) -> None:
    """A plugin's ``# @package _global_`` suite file (``suite: {type: ...}``, a ``sim`` override) composes."""
    from hydra import compose, initialize_config_dir

    from mtlfd.paths import config_dir
    from mtlfd.plugins import store_plugin_configs

    _plugin(tmp_path, "my_suite", {
        "__init__.py": "from mtlfd.eval.suites import tiny\n"
                       "from mtlfd.registries import SUITES\nSUITES.register('tiny_again', tiny)\n",
        "conf/suite/tiny_again.yaml": "# @package _global_\ndefaults:\n  - override /sim: tiny\n"
                                      "suite:\n  type: tiny_again\n  seeds: [7]\n",
    })  # fmt: skip
    load_components()
    monkeypatch.setenv("MTLFD_PLUGIN_DIRS", str(tmp_path))
    load_plugins()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("evaluate", overrides=["suite=tiny_again"])
    assert cfg.suite.type == "tiny_again" and list(cfg.suite.seeds) == [7]
    assert cfg.sim.town.nx == 3  # conf/sim/tiny.yaml, through the option's own defaults list
    misnamed = tmp_path / "misnamed" / "conf" / "suite" / "tiny_twice.yaml"
    misnamed.parent.mkdir(parents=True)
    misnamed.write_text("# @package _global_\nsuite:\n  type: tiny_again\n")
    with pytest.raises(PluginError, match=r"tiny_twice.yaml: option file name 'tiny_twice' must equal its "
                       r"registry key, but it says type: tiny_again"):  # fmt: skip
        store_plugin_configs(misnamed.parents[1], "misnamed")


def test_a_broken_plugin_breaks_commands_in_one_line_and_not_import(tmp_path: Path) -> None:
    _plugin(tmp_path, "broken", {"__init__.py": "raise ImportError('needs the foo package')\n"})
    clis = "mtlfd.cli.train, mtlfd.cli.evaluate, mtlfd.cli.generate, mtlfd.cli.report, mtlfd.cli.dataset"
    heavy = "('torch', 'highway_env', 'lightning', 'mtlfd_plugin_broken')"
    run = _run(["-c", f"import sys, {clis}; print(sorted(m for m in {heavy} if m in sys.modules))"], tmp_path)
    assert run.returncode == 0 and run.stdout.strip() == "[]", run.stderr
    train = _run(["-m", "mtlfd.cli.train", "--cfg", "job"], tmp_path)
    assert train.returncode == 2
    where = tmp_path / "broken" / "__init__.py"
    assert train.stderr.strip().splitlines() == [
        f"mtlfd-train: plugin {where}:1 failed to load: ImportError: needs the foo package"
    ]
    helped = _run(["-m", "mtlfd.cli.evaluate", "--help"], tmp_path)
    assert helped.returncode == 0 and helped.stdout.startswith("evaluate is powered by Hydra")


@pytest.mark.slow
def test_a_plugin_checkpoint_evaluates_in_two_worker_processes(tmp_path: Path) -> None:
    # The example plugin's fusion (plugins/gated_fusion), trained 2 steps, then driven by evaluation
    # workers: fresh processes, which must load the plugin themselves to rebuild the network.
    from fixtures_data import make_synthetic_store

    data = make_synthetic_store(tmp_path / "demos", [20, 20], height=36, width=64)
    env = {k: v for k, v in os.environ.items() if not k.startswith("MTLFD_")}
    env["OMP_NUM_THREADS"] = "1"
    train = subprocess.run(
        [sys.executable, str(REPO_ROOT / "train.py"), "fusion=gated", "encoder=small_cnn",
         "encoder.channels=[8,8,8,8,8]", "model.feature_dim=16", "data.history=2", f"data.path={data}",
         "data.generate=null", "data.batch_size=4", "data.val_fraction=0.25", "trainer=cpu",
         "trainer.max_steps=2", "trainer.val_check_interval=2", "trainer.enable_progress_bar=false",
         f"hydra.run.dir={tmp_path}/run"],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr[-3000:]
    ckpt = tmp_path / "run" / "checkpoints" / "last.ckpt"
    evaluate = subprocess.run(
        [sys.executable, "-m", "mtlfd.cli.evaluate", f"checkpoint={ckpt}", "suite=tiny", "workers=2",
         "suite.seeds=[0,1]", "suite.cells=[[straight,empty]]", "~suite.towns.heldout", "sim.stuck_s=3",
         "progress=false", f"hydra.run.dir={tmp_path}/eval"],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600,
    )  # fmt: skip
    assert evaluate.returncode == 0, evaluate.stderr[-3000:]
    results = json.loads((tmp_path / "eval" / "closed_loop.json").read_text())
    assert len(results["episodes"]) == 2


class _NoObsDim(torch.nn.Module):
    """A fusion that forgets the ``obs_dim`` and ``control_dim`` its contract asks for."""

    def __init__(self, feature_dim: int, **_: object) -> None:
        super().__init__()
        self.lin = torch.nn.Linear(feature_dim, feature_dim)


class _ReadsValues(torch.nn.Module):
    """An encoder whose forward reads a tensor's value (``.item()``)."""

    def __init__(self, in_channels: int, out_dim: int = 16) -> None:
        super().__init__()
        self.in_channels, self.out_dim = in_channels, out_dim
        self.conv = torch.nn.Conv2d(in_channels, out_dim, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.mean().item() > 2.0:
            x = x / 2
        return self.conv(x).mean(dim=(2, 3))


@pytest.mark.parametrize(
    ("kind", "said"),
    [
        ("fusion", r"^fusion 'no_obs_dim' \(test_plugins._NoObsDim\) has no attribute 'obs_dim', which the "
         r"network reads; a fusion sets these attributes in __init__: obs_dim, control_dim"),
        ("encoder", r"^encoder 'reads_values' reads a tensor's value at .*test_plugins.py:\d+ "
         r"\(if x.mean\(\).item\(\) > 2.0:\), which a model component must not do"),
    ],
)  # fmt: skip
def test_a_component_that_breaks_its_contract_is_one_sentence(kind: str, said: str) -> None:
    from mtlfd.cli.train import check_model
    from mtlfd.registries import ENCODERS

    load_components()
    model = {
        "history": 2,
        "encoder": {"type": "small_cnn"},
        "fusion": {"type": "attention"},
        "feature_dim": 16,
    }
    registry, name, factory = {
        "fusion": (FUSIONS, "no_obs_dim", _NoObsDim),
        "encoder": (ENCODERS, "reads_values", _ReadsValues),
    }[kind]
    registry.register(name, factory)
    try:
        with pytest.raises(ValueError, match=said):
            check_model({**model, kind: {"type": name}}, {"sensors": {"rgb": {"width": 32, "height": 24}}})
    finally:
        registry.unregister(name)


def test_two_plugin_folders_with_one_name_are_an_error(tmp_path: Path, monkeypatch) -> None:
    for folder in ("a", "b"):
        _plugin(tmp_path / folder, "twin", {"__init__.py": ""})
    load_components()
    monkeypatch.setenv("MTLFD_PLUGIN_DIRS", str(tmp_path / "a"))
    try:
        load_plugins()
        load_plugins()  # the same folder found again: a no-op
        monkeypatch.setenv("MTLFD_PLUGIN_DIRS", f"{tmp_path / 'a'}{os.pathsep}{tmp_path / 'b'}")
        with pytest.raises(PluginError, match=r"^two plugins are named 'twin': .*a/twin/__init__.py and "
                           r".*b/twin/__init__.py; rename one of them"):  # fmt: skip
            load_plugins()
    finally:
        plugins._loaded.pop("twin", None)
        sys.modules.pop("mtlfd_plugin_twin", None)


def test_an_empty_registry_says_that_nothing_is_loaded_rather_than_listing_nothing() -> None:
    with pytest.raises(RegistryError, match=r"^unknown fusion 'x'; no fusion is registered at all \(load"):
        Registry("fusion").get("x")
