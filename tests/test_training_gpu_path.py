"""The GPU training path, run on the CPU: trainer=gpu's settings, channels_last, bf16, torch.compile,
and the run-time estimate a long run prints before it gets going."""

from __future__ import annotations

import logging

import pytest
import torch
from fixtures_scripts import load_script
from fixtures_training import SMALL_RUN, SyntheticDataModule, synthetic_batch
from hydra import compose, initialize_config_dir

from mtlfd.eval.policy import Policy
from mtlfd.paths import config_dir
from mtlfd.training.callbacks import RunTimeEstimate, format_duration
from mtlfd.training.module import MTLfDModule
from mtlfd.training.train import load_components, train

torch.set_num_threads(1)
load_components()

MODEL = {
    "history": 6,
    "encoder": {"type": "small_cnn", "channels": [8, 8, 16, 16, 32]},
    "fusion": {"type": "attention", "slots": 8},
    "feature_dim": 32,
}
#: trainer=gpu as it would run on a GPU machine, moved to the CPU (pinning needs CUDA).
ON_CPU = ["trainer=gpu", "trainer.accelerator=cpu", "data.pin_memory=false"]


def _compose(tmp_path, overrides: list[str]):
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose("train", overrides=[*overrides, f"paths.output_dir={tmp_path}"])


def test_trainer_gpu_turns_every_gpu_setting_on(tmp_path) -> None:
    cfg = _compose(tmp_path, ["trainer=gpu"])
    assert (cfg.trainer.accelerator, cfg.trainer.precision) == ("gpu", "bf16-mixed")
    assert cfg.model.channels_last and cfg.data.pin_memory and cfg.model.compile is False
    assert cfg.trainer.max_steps == 20000  # the rest is trainer/default.yaml
    assert _compose(tmp_path, ["experiment=paper"]).trainer.precision == "bf16-mixed"


def test_trainer_gpu_settings_train_on_the_cpu(tmp_path) -> None:
    """bf16-mixed autocast and channels_last weights, through train(cfg), the estimate callback included."""
    cfg = _compose(tmp_path, [*ON_CPU, *SMALL_RUN, "trainer.max_steps=10"])
    result = train(cfg, datamodule=SyntheticDataModule(n_train=40, n_val=8, batch_size=4))
    assert result["global_step"] == 10 and result["metrics"]["train/loss"] is not None
    Policy.from_checkpoint(result["last_checkpoint"])  # channels_last weights load as usual


def test_channels_last_network_computes_the_same(tmp_path) -> None:
    batch = synthetic_batch(batch=2)
    plain = MTLfDModule(MODEL, {"type": "full"}).eval()
    nhwc = MTLfDModule({**MODEL, "channels_last": True}, {"type": "full"}).eval()
    nhwc.load_state_dict(plain.state_dict())
    assert nhwc.net.encoder.features[0].weight.is_contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        a = plain(batch["frames"], batch["speed"], batch["command"])["controls"]
        b = nhwc(batch["frames"], batch["speed"], batch["command"])["controls"]
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


@pytest.mark.slow
def test_compile_option_trains_and_keeps_checkpoints_plain(tmp_path) -> None:
    """model.compile=true on a tiny model: the same outputs and state_dict keys, a loadable checkpoint."""
    batch = synthetic_batch(batch=2)
    plain = MTLfDModule(MODEL, {"type": "full"}).eval()
    compiled = MTLfDModule({**MODEL, "compile": True}, {"type": "full"}).eval()
    assert compiled.state_dict().keys() == plain.state_dict().keys()
    compiled.load_state_dict(plain.state_dict())
    with torch.no_grad():
        a = plain(batch["frames"], batch["speed"], batch["command"])["controls"]
        b = compiled(batch["frames"], batch["speed"], batch["command"])["controls"]
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    cfg = _compose(tmp_path, [*ON_CPU, *SMALL_RUN, "model.compile=true", "trainer.max_steps=10"])
    result = train(cfg, datamodule=SyntheticDataModule(n_train=40, n_val=8, batch_size=4))
    assert result["global_step"] == 10
    Policy.from_checkpoint(result["last_checkpoint"])


def test_run_time_estimate_names_the_total_and_the_cpu_recipe(tmp_path, caplog) -> None:
    estimate = RunTimeEstimate(warmup=1, steps=2, cpu_warn_hours=0.0)
    module = MTLfDModule(MODEL, {"type": "full"})
    import lightning.pytorch as pl

    trainer = pl.Trainer(
        accelerator="cpu", max_steps=4, logger=False, enable_checkpointing=False,
        enable_progress_bar=False, callbacks=[estimate], limit_val_batches=0, default_root_dir=tmp_path,
    )  # fmt: skip
    with caplog.at_level(logging.INFO, logger="mtlfd.training.callbacks"):
        trainer.fit(module, datamodule=SyntheticDataModule(n_train=40, n_val=8, batch_size=4))
    assert estimate.estimate is not None and estimate.estimate["remaining_steps"] == 1
    assert estimate.estimate["remaining_s"] == pytest.approx(estimate.estimate["step_s"])
    message = caplog.text
    assert "s/step on cpu" in message and "samples/s" in message and "the remaining 1 steps take" in message
    assert "on a CPU the CPU-sized recipe is: python train.py encoder=small_cnn" in message


def test_durations_read_at_a_glance() -> None:
    assert [format_duration(s) for s in (42, 17 * 60, 5.3 * 3600, 2.1 * 86400)] == [
        "42 s", "17 min", "5.3 h", "2.1 days"
    ]  # fmt: skip


def test_gpu_benchmark_runs_every_row_kind_on_the_cpu(tmp_path) -> None:
    """benchmarks/gpu_train.py --smoke: data-only, pipeline, model-only and latency rows, tiny sizes."""
    bench = load_script("benchmarks/gpu_train.py")
    results = bench.main(["--smoke", "--out", str(tmp_path)])
    kinds = [r["row"] for r in results["training"]]
    assert kinds == ["data only, 0 workers", "data only, 1 workers", "pipeline", "model only"]
    assert all(r["samples_s"] > 0 for r in results["training"])
    assert {(r["encoder"], r["precision"]) for r in results["latency"]} == {
        ("small_cnn", "32"),
        ("small_cnn", "bf16"),
    }
    assert "| pipeline | small_cnn | bf16-mixed | True | False |" in (tmp_path / "gpu_train.md").read_text()
