"""Plugins: the shipped example works by name, and a plugin written from docs/plugins.md is picked up."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from mtlfd import plugins
from mtlfd.models import build_network
from mtlfd.paths import REPO_ROOT
from mtlfd.plugins import load_plugins
from mtlfd.registries import FUSIONS
from mtlfd.registry import RegistryError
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
    with pytest.raises(RegistryError, match="fusion 'attention' is already registered"):
        load_plugins()
    assert "clash" not in plugins._loaded and "mtlfd_plugin_clash" not in sys.modules  # nothing half-loaded
