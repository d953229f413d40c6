"""mtlfd-export and Policy.from_export: parity with the checkpoint, closed-loop equality, clear errors."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from fixtures_data import real_dataset_path

from mtlfd.cli.export import default_out_dir, export
from mtlfd.data.windows import load_windows
from mtlfd.deploy.export import FORMATS, PARITY_TOL, export_checkpoint, flat_outputs
from mtlfd.deploy.runtime import ExportedModel, ExportedPolicy, ExportError
from mtlfd.eval.evaluate import training_data_spec
from mtlfd.eval.policy import CheckpointError, Policy, policy_runtime
from mtlfd.eval.runner import PolicySpec
from mtlfd.models.mtlfd import DEFAULT_HEADS, check_model_config
from mtlfd.overlay import frame_info_from_output, render_frame
from mtlfd.plugins import load_builtins, load_plugins
from mtlfd.registries import ENCODERS, FUSIONS
from mtlfd.registry import RegistryError
from mtlfd.training.module import MTLfDModule

# built-ins and the in-repo plugins (the gated fusion) before conftest snapshots the registries
load_builtins("models")
load_plugins()

H, W, T = 36, 64, 6  # the real test dataset's camera; the paper's history
#: The cheap combinations run in the fast set; every other encoder x fusion is a slow test.
FAST = {("small_cnn", "attention", "onnx"), ("small_cnn", "attention", "torchscript")}
#: Every head, the optional speed head included, so every output kind is exported.
HEADS = {**DEFAULT_HEADS, "speed": {"type": "mlp", "hidden": [32]}}


def model_config(encoder: str = "small_cnn", fusion: str = "attention", **extra) -> dict:
    enc = {"type": encoder, "channels": [8, 8, 16, 16, 16]} if encoder == "small_cnn" else {"type": encoder}
    return {
        "history": T,
        "encoder": enc,
        "fusion": {"type": fusion},
        "feature_dim": 64,
        "heads": HEADS,
        **extra,
    }


def _valid(encoder: str, fusion: str) -> bool:
    """Whether the registry accepts the pair (a spatial fusion needs an encoder with a spatial map)."""
    try:
        check_model_config(model_config(encoder, fusion))
    except ValueError:
        return False
    return True


CASES = [
    pytest.param(e, f, fmt, marks=() if (e, f, fmt) in FAST else pytest.mark.slow, id=f"{e}-{f}-{fmt}")
    for e in ENCODERS.names()
    for f in FUSIONS.names()
    if _valid(e, f)
    for fmt in ("onnx", "torchscript")
]


def make_checkpoint(path: Path, encoder: str = "small_cnn", fusion: str = "attention", **extra) -> Path:
    """A checkpoint written by Lightning for a freshly initialised network with the test camera
    (``extra``: more model config, e.g. the control path)."""
    torch.manual_seed(0)
    model = model_config(encoder, fusion, **extra)
    spec = {"history": T, "height": H, "width": W, "camera": {"type": "front_camera", "fov_deg": 100.0}}
    module = MTLfDModule(model=model, loss={"type": "full", "speed": 0.05}, data_spec=spec)
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(module)
    trainer.save_checkpoint(path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "best.ckpt")


@pytest.fixture(scope="module")
def exports(checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("export")
    return {fmt: export_checkpoint(checkpoint, root / fmt, fmt).parent for fmt in ("onnx", "torchscript")}


@pytest.fixture(scope="session")
def recorded_windows(tmp_path_factory: pytest.TempPathFactory) -> dict[str, torch.Tensor]:
    """16 windows of the real tiny-town dataset, as the DataLoader serves them (uint8 frames)."""
    train, _, _ = load_windows(str(real_dataset_path(tmp_path_factory)), T, 0.0, 1.0)
    return train.__getitems__(np.linspace(0, len(train) - 1, 16).astype(int).tolist())


def _export_and_run(ckpt: Path, fmt: str, windows: dict, tmp_path: Path) -> tuple[dict, dict]:
    """The export's outputs and the checkpoint's network's, on the same recorded windows."""
    exported = ExportedModel(export_checkpoint(ckpt, tmp_path / "export", fmt))
    net = Policy.from_checkpoint(ckpt).net
    frames, speed, command = (windows[k] for k in ("frames", "speed", "command"))
    with torch.no_grad():
        expected = net(frames.permute(0, 1, 4, 2, 3).float() / 255, speed, command)
    return exported.run(frames.numpy(), speed.numpy(), command.numpy()), expected


@pytest.mark.parametrize(("encoder", "fusion", "fmt"), CASES)
def test_export_matches_the_checkpoint_on_recorded_windows(
    encoder: str, fusion: str, fmt: str, recorded_windows: dict, tmp_path: Path
) -> None:
    ckpt = make_checkpoint(tmp_path / "model.ckpt", encoder, fusion)
    got, expected = _export_and_run(ckpt, fmt, recorded_windows, tmp_path)
    assert got["controls"].shape == (16, 3)
    np.testing.assert_allclose(got["controls"], expected["controls"].numpy(), atol=PARITY_TOL, rtol=0)
    # every output of the network is a named output: auxiliary heads and each attention stage
    flat = flat_outputs(expected)
    assert sorted(got) == sorted(flat) and {"presence_logits", "predicted_speed"} <= set(got)
    for key, value in flat.items():
        np.testing.assert_allclose(got[key], value.numpy(), atol=1e-3, rtol=1e-4, err_msg=key)


@pytest.mark.parametrize("control_input", ["predictions", "both", "split"])
def test_every_control_path_exports_with_parity(
    control_input: str, recorded_windows: dict, tmp_path: Path
) -> None:
    ckpt = make_checkpoint(tmp_path / "model.ckpt", control_input=control_input)
    got, expected = _export_and_run(ckpt, "onnx", recorded_windows, tmp_path)
    np.testing.assert_allclose(got["controls"], expected["controls"].numpy(), atol=PARITY_TOL, rtol=0)


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_from_export_drives_like_the_checkpoint(fmt: str, checkpoint: Path, exports: dict) -> None:
    reference, exported = Policy.from_checkpoint(checkpoint), Policy.from_export(exports[fmt])
    assert (exported.history, exported.data_spec.height, exported.data_spec.width) == (T, H, W)
    rng = np.random.default_rng(0)
    for step in range(T + 2):  # past a full window: the rolling history must match too
        obs = {"rgb": rng.integers(0, 256, (H, W, 3), np.uint8), "speed": [3.0 + step], "command": step % 4}
        np.testing.assert_allclose(exported.act(obs), reference.act(obs), atol=PARITY_TOL, rtol=0)
    assert set(exported.last_output) == set(reference.last_output)  # the same output dict, by key
    # the overlays draw the exported policy's attention maps and auxiliary predictions
    info = frame_info_from_output(obs["rgb"], 1, 3.0, exported.last_output)
    assert set(info.attention) == {"speed", "command", "affordances", "primitives"}
    assert render_frame(info).ndim == 3
    exported.reset()
    reference.reset()
    np.testing.assert_allclose(exported.act(obs), reference.act(obs), atol=PARITY_TOL, rtol=0)


def test_spec_names_the_camera_the_names_and_the_check(exports: dict, checkpoint: Path) -> None:
    spec = json.loads((exports["onnx"] / "spec.json").read_text())
    assert (spec["history"], spec["height"], spec["width"], spec["camera"]["fov_deg"]) == (T, H, W, 100.0)
    assert spec["inputs"]["frames"]["shape"] == ["batch", T, H, W, 3]
    assert spec["names"]["controls"] == ["steer", "throttle", "brake"]
    assert spec["outputs"][:3] == ["controls", "affordances", "primitive_logits"]
    assert "attention.speed" in spec["outputs"] and "predicted_speed" in spec["outputs"]
    assert spec["check"]["max_abs_diff"]["controls"] <= PARITY_TOL
    assert spec["versions"]["torch"] == torch.__version__
    # mtlfd-evaluate reads the training camera from the spec like from a checkpoint
    spec = training_data_spec(PolicySpec("export", export=str(exports["onnx"])))
    assert (spec.height, spec.width, spec.fov_deg) == (H, W, 100.0)


def test_camera_of_another_size_is_one_sentence(exports: dict) -> None:
    policy = Policy.from_export(exports["onnx"])
    env = SimpleNamespace(observation_space={"rgb": SimpleNamespace(shape=(180, 320, 3))}, unwrapped=None)
    with pytest.raises(CheckpointError, match=r"trained on 64x36 frames, not the 320x180 of the env camera"):
        policy.check_env(env)
    run = policy.model.run
    with pytest.raises(ExportError, match=r"64x36 frames, not the 320x180 of the input frames \(1, 6, 180"):
        run(np.zeros((1, T, 180, 320, 3), np.uint8), np.zeros(1), np.zeros(1))
    with pytest.raises(ExportError, match=r"windows of 6 frames, not the 2 of the input frames \(1, 2, 36"):
        run(np.zeros((1, 2, H, W, 3), np.uint8), np.zeros(1), np.zeros(1))
    with pytest.raises(ExportError, match=r"takes uint8 frames \(B, 6, 36, 64, 3\), got float32 \(1, 6, 36"):
        run(np.zeros((1, T, H, W, 3), np.float32), np.zeros(1), np.zeros(1))


def test_bad_export_requests_fail_before_any_work(checkpoint: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"format='tflite' is not an export format; choose one of onnx, "):
        export({"checkpoint": str(tmp_path / "not_read.ckpt"), "format": "tflite"})
    ckpt = torch.load(checkpoint, weights_only=True)
    ckpt["hyper_parameters"]["model"]["fusion"]["type"] = "my_plugin_fusion"
    torch.save(ckpt, tmp_path / "plugin.ckpt")
    said = r"unknown fusion 'my_plugin_fusion'; valid names: .*plugin.*in a folder of MTLFD_PLUGIN_DIRS"
    with pytest.raises(CheckpointError, match=said):
        export({"checkpoint": str(tmp_path / "plugin.ckpt"), "format": "onnx"})
    assert not (tmp_path / "export").exists()
    with pytest.raises(ExportError, match="does not exist; make one with mtlfd-export"):
        Policy.from_export(tmp_path / "nowhere")


def test_eval_reaches_the_export_runtime_through_its_registry(tmp_path: Path) -> None:
    # eval sits below deploy, so it finds the runtime that deploy registers instead of importing it
    assert policy_runtime("export") is ExportedPolicy
    with pytest.raises(RegistryError, match=r"unknown policy runtime 'tensorrt'; valid names: export"):
        policy_runtime("tensorrt")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "spec.json").write_text("{not json")
    with pytest.raises(ExportError, match=r"export spec .*broken/spec.json is unreadable"):
        training_data_spec(PolicySpec("export", export=str(tmp_path / "broken")))


def test_cli_writes_next_to_the_checkpoint_by_default(checkpoint: Path) -> None:
    spec = export({"checkpoint": str(checkpoint), "format": "torchscript"})
    assert (
        spec.parent
        == default_out_dir(checkpoint, "torchscript")
        == checkpoint.parent / "export/best_torchscript"
    )
    assert (spec.parent / "policy.pt").is_file()


@pytest.mark.slow
def test_exports_score_like_the_checkpoint_closed_loop(tmp_path: Path) -> None:
    """Same suite, same seeds: the checkpoint and both exports drive the same episodes to the same scores."""
    from fixtures_data import tiny_sim_cfg

    from mtlfd.eval.runner import run_suite
    from mtlfd.eval.suites import build_suite

    # an untrained network brakes as much as it accelerates and never moves: bias the control head to
    # full throttle, so the car drives and its steering (from the images) decides the trajectory
    ckpt = torch.load(make_checkpoint(tmp_path / "drive.ckpt"), weights_only=True)
    last_bias = [k for k in ckpt["state_dict"] if k.startswith("net.control_head") and k.endswith("bias")][-1]
    ckpt["state_dict"][last_bias] = torch.tensor([0.0, 4.0, -4.0])
    torch.save(ckpt, tmp_path / "drive.ckpt")
    exports = {fmt: export_checkpoint(tmp_path / "drive.ckpt", tmp_path / fmt, fmt).parent for fmt in FORMATS}
    sim = {**tiny_sim_cfg(), "max_time_s": 8.0}
    suite = build_suite("t", sim, {"train": {}}, {"empty": {"n_vehicles": 0, "n_pedestrians": 0}},
                        cells=(("straight", "empty"),), seeds=(0, 1), episodes=1)  # fmt: skip
    specs = [PolicySpec("checkpoint", str(tmp_path / "drive.ckpt"))]
    specs += [PolicySpec("export", export=str(path)) for path in exports.values()]
    rows = [run_suite(suite, spec, workers=1, progress=False)["episodes"] for spec in specs]
    assert all(r["distance_m"] > 5.0 for r in rows[0])  # it drove
    numbers = ("distance_m", "driving_score", "route_completion", "duration_s")
    for other in rows[1:]:
        assert [(r["id"], r["end_reason"]) for r in other] == [(r["id"], r["end_reason"]) for r in rows[0]]
        for got, expected in zip(other, rows[0], strict=True):
            assert {k: got[k] for k in numbers} == pytest.approx({k: expected[k] for k in numbers}, abs=1e-3)
