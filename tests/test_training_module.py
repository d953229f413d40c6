"""MTLfDModule: plain-container checkpoints that reload without Hydra, metrics, precision, schedules."""

from __future__ import annotations

import math

import lightning.pytorch as pl
import pytest
import torch
from fixtures_training import SyntheticDataModule, synthetic_batch

from mtlfd import names
from mtlfd.training.losses import build_weights
from mtlfd.training.metrics import Figure3Metrics
from mtlfd.training.module import MTLfDModule, resolve_heads

torch.set_num_threads(1)

MODEL = {
    "history": 6,
    "encoder": {"type": "small_cnn", "channels": [8, 8, 16, 16, 32]},
    "fusion": {"type": "attention", "slots": 8},
    "feature_dim": 32,
}

N_AFF = len(names.AFFORDANCES)


def _fit(
    tmp_path,
    precision: str = "32-true",
    scheduler: dict | None = None,
    steps: int = 4,
    model: dict | None = None,
    loss: dict | None = None,
) -> pl.Trainer:
    module = MTLfDModule(
        model or MODEL,
        loss or {"type": "full"},
        {"_target_": "torch.optim.Adam", "lr": 1e-3},
        scheduler,
        {"history": 6, "height": 36, "width": 64, "camera": {"fov_deg": 100.0}},
    )
    trainer = pl.Trainer(
        max_steps=steps,
        default_root_dir=tmp_path,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        precision=precision,
        val_check_interval=2,
        check_val_every_n_epoch=None,
        num_sanity_val_steps=0,
        accelerator="cpu",
    )
    trainer.fit(module, datamodule=SyntheticDataModule(n_train=16, n_val=8))
    return trainer


def test_checkpoint_reloads_without_hydra_and_predicts_identically(tmp_path) -> None:
    trainer = _fit(tmp_path)
    path = tmp_path / "m.ckpt"
    trainer.save_checkpoint(path)
    raw = torch.load(path, weights_only=True)  # plain containers only: no pickled code
    assert raw["hyper_parameters"]["data_spec"]["camera"] == {"fov_deg": 100.0}
    reloaded = MTLfDModule.load_from_checkpoint(path, map_location="cpu").eval()
    original = trainer.lightning_module.eval()
    batch = synthetic_batch(batch=3)
    with torch.no_grad():
        a = original(batch["frames"], batch["speed"], batch["command"])
        b = reloaded(batch["frames"], batch["speed"], batch["command"])
    for key in ("controls", "affordances", "primitive_logits"):
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)


def test_bf16_mixed_trains_on_cpu(tmp_path) -> None:
    trainer = _fit(tmp_path, precision="bf16-mixed")
    assert trainer.global_step == 4
    assert math.isfinite(float(trainer.callback_metrics["val/control_mse"]))


@pytest.mark.parametrize(
    ("scheduler", "ratio"),
    [
        ({"_target_": "torch.optim.lr_scheduler.StepLR", "step_size": 2, "gamma": 0.5}, 0.25),
        ({"_target_": "torch.optim.lr_scheduler.CosineAnnealingLR", "T_max": 4, "eta_min": 1e-4}, 0.1),
    ],
)
def test_lr_decays_per_step(tmp_path, scheduler: dict, ratio: float) -> None:
    trainer = _fit(tmp_path, scheduler=scheduler)
    lr = trainer.optimizers[0].param_groups[0]["lr"]
    assert lr == pytest.approx(1e-3 * ratio)


def test_bad_optim_config_fails_before_building() -> None:
    adam = {"_target_": "torch.optim.Adam", "lr": 1e-3}
    with pytest.raises(
        ValueError, match=r"scheduler._target_ 'torch.optim.lr_scheduler.Linear' is not a .*LRScheduler class"
    ):
        MTLfDModule(MODEL, {"type": "full"}, adam, {"_target_": "torch.optim.lr_scheduler.Linear"})
    with pytest.raises(ValueError, match=r"optimizer._target_ 'torch.nn.Linear' is not a torch.optim"):
        MTLfDModule(MODEL, {"type": "full"}, {"_target_": "torch.nn.Linear"})
    with pytest.raises(ValueError, match=r"optimizer\.lr must be > 0, got -1"):
        MTLfDModule(MODEL, {"type": "full"}, {**adam, "lr": -1})


def test_the_optimizer_group_builds_any_torch_optimizer(tmp_path) -> None:
    sgd = {"_target_": "torch.optim.SGD", "lr": 0.05, "momentum": 0.9}
    module = MTLfDModule(MODEL, {"type": "full"}, sgd)
    configured = module.configure_optimizers()
    assert type(configured["optimizer"]) is torch.optim.SGD and "lr_scheduler" not in configured
    assert configured["optimizer"].param_groups[0]["momentum"] == 0.9


def test_figure3_metrics_on_known_values() -> None:
    metrics = Figure3Metrics()
    batch = synthetic_batch(batch=2)
    batch["controls"] = torch.tensor([[0.0, 1.0, 0.0], [0.5, 0.0, 1.0]])
    batch["affordance_mask"][:] = False
    batch["affordance_mask"][0, 0] = True
    batch["affordances"][0, 0] = 20.0
    batch["primitives"] = torch.zeros(2, 8)
    batch["primitives"][0, 1] = 1.0
    outputs = {
        "controls": torch.tensor([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0]]),
        "affordances": torch.zeros(2, N_AFF),
        "primitive_logits": torch.full((2, 8), -1.0),
    }
    outputs["affordances"][0, 0] = 15.0 / names.affordance_scales()[0]  # predicts 15 m, truth 20 m
    metrics.update(outputs, batch)
    m = metrics.compute()
    assert m["control_mse_throttle"] == pytest.approx(0.125) and m["control_mse_brake"] == pytest.approx(0.5)
    assert m["affordance_mae_lead_distance"] == pytest.approx(5.0)
    assert math.isnan(m["affordance_mae_lead_speed"])  # never valid: NaN, not 0
    assert m["primitive_accuracy"] == pytest.approx(0.5)  # sample 0 misses speed_up
    assert m["primitive_accuracy_speed_up"] == pytest.approx(0.5)
    assert m["primitive_accuracy_halt"] == pytest.approx(1.0)


def test_speed_head_is_switched_by_its_loss_weight(tmp_path) -> None:
    """aux.speed > 0 alone builds the speed head; the checkpoint rebuilds it; presence is logged."""
    trainer = _fit(tmp_path, loss={"type": "full", "speed": 0.05, "l2": "weights"}, steps=2)
    module = trainer.lightning_module
    assert module.net.speed_head is not None and module.hparams["model"]["heads"]["speed"]["type"] == "mlp"
    metrics = trainer.callback_metrics
    for key in ("val/speed_mae", "val/presence_accuracy", "val/presence_chance_accuracy", "val/primitive_f1"):
        assert math.isfinite(float(metrics[key])), key
    path = tmp_path / "speed.ckpt"
    trainer.save_checkpoint(path)
    assert MTLfDModule.load_from_checkpoint(path, map_location="cpu").net.speed_head is not None
    assert MTLfDModule(MODEL, {"type": "full"}).net.speed_head is None  # off by default
    with pytest.raises(ValueError, match=r"model\.heads\.speed is set but aux\.speed=0"):
        resolve_heads({**MODEL, "heads": {"speed": {"type": "mlp"}}}, build_weights("full"))


def test_checkpoint_without_presence_heads_still_loads(tmp_path) -> None:
    heads = {"affordances": {"type": "mlp"}, "primitives": {"type": "mlp"}, "controls": {"type": "control"}}
    trainer = _fit(tmp_path, model={**MODEL, "heads": heads}, steps=2)
    path = tmp_path / "old.ckpt"
    trainer.save_checkpoint(path)
    reloaded = MTLfDModule.load_from_checkpoint(path, map_location="cpu")
    assert reloaded.net.presence_head is None
    assert "val/presence_accuracy" not in trainer.callback_metrics


def test_primitive_f1_and_chance_on_known_values() -> None:
    metrics = Figure3Metrics()
    batch = synthetic_batch(batch=4)
    batch["primitives"] = torch.zeros(4, 8)
    batch["primitives"][:3, 0] = 1.0  # do_nothing on 3 of 4 samples, nothing else ever
    logits = torch.full((4, 8), -1.0)
    logits[:2, 0] = 1.0  # 2 true positives, 1 false negative
    outputs = {
        "controls": batch["controls"],
        "affordances": torch.zeros(4, N_AFF),
        "primitive_logits": logits,
    }
    metrics.update(outputs, batch)
    m = metrics.compute()
    # do_nothing F1 = 2*2 / (2 + 3) = 0.8; the 7 labels never present nor predicted score 1
    assert m["primitive_f1"] == pytest.approx((0.8 + 7) / 8)
    assert m["primitive_chance_exact"] == pytest.approx(0.75)  # the vector "do_nothing only"
    assert m["primitive_chance_label_accuracy"] == pytest.approx((0.75 + 7) / 8)
    assert m["primitive_label_accuracy"] == pytest.approx((0.75 + 7) / 8)
    assert "presence_accuracy" not in m  # no presence head in these outputs
    batch["affordance_mask"][:] = False
    batch["affordance_mask"][:3, 0] = True  # lead present on 3 of 4 windows, nothing else ever
    presence = torch.full((4, N_AFF), -5.0)  # "absent" everywhere: wrong on the 3 leads
    metrics.reset()
    metrics.update({**outputs, "presence_logits": presence}, batch)
    m = metrics.compute()
    assert m["presence_accuracy_lead_distance"] == pytest.approx(0.25)
    assert m["presence_accuracy"] == pytest.approx((0.25 + N_AFF - 1) / N_AFF)
    assert m["presence_chance_accuracy"] == pytest.approx((0.75 + N_AFF - 1) / N_AFF)
