"""The human driver's key and gamepad mappings (no screen needed)."""

from __future__ import annotations

import numpy as np
import pytest

import mtlfd.sim.human  # noqa: F401  (registers "human")
from mtlfd.registries import EXPERTS
from mtlfd.sim.human import controls_from_gamepad, controls_from_keys


def test_keys_ramp_steering_and_set_pedals():
    c = controls_from_keys({"right": True, "throttle": True}, 0.0, 0.1)
    assert c == pytest.approx([0.2, 1.0, 0.0])
    c = controls_from_keys({"left": True, "brake": True}, 0.0, 0.1)
    assert c == pytest.approx([-0.2, 0.0, 1.0])
    assert controls_from_keys({"right": True}, 0.95, 0.1)[0] == 1.0  # clipped at full lock


def test_released_keys_recentre_without_overshoot():
    assert controls_from_keys({}, 0.5, 0.1)[0] == pytest.approx(0.2)
    assert controls_from_keys({}, 0.1, 0.1)[0] == 0.0
    assert controls_from_keys({}, -0.1, 0.1)[0] == 0.0


def test_gamepad_axes_map_to_controls():
    c = controls_from_gamepad([-0.5, 0.0, -1.0, 0.0, 0.0, 1.0])
    assert c == pytest.approx([-0.5, 1.0, 0.0])
    assert controls_from_gamepad([]) == pytest.approx(np.zeros(3))


def test_human_is_a_registered_expert():
    assert "human" in EXPERTS


def test_the_window_shows_the_recorded_camera_in_real_time(monkeypatch) -> None:
    """Headless (SDL's dummy video driver): the window holds the scaled front camera, calls are paced."""
    import time

    import numpy as np
    from fixtures_data import tiny_sim_cfg

    from mtlfd.sim.rollout import Demonstrator

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    pygame = __import__("pygame")
    cfg = tiny_sim_cfg()
    cfg["expert"] = {"type": "human", "record_hz": 10.0, "scale": 2}
    demo = Demonstrator(cfg, seed=3, max_frames=5)
    start = time.monotonic()
    records = list(demo)
    assert time.monotonic() - start >= 4 * 0.1 - 0.02  # 5 decisions, 1 / record_hz apart
    window = pygame.surfarray.array3d(pygame.display.get_surface()).transpose(1, 0, 2)
    height, width = records[-1].rgb.shape[:2]
    assert window.shape == (2 * height, 2 * width, 3)
    shown = window[::2, ::2][height // 2 :]  # below the speed / command line
    camera = demo.expert.show(demo.world)[height // 2 :]  # the camera of the world as it is now
    assert np.abs(shown.astype(int) - camera.astype(int)).mean() < 30  # the same picture (one step apart)
    assert all(np.isfinite(r.controls).all() and r.controls[1] == 0 for r in records)  # no key held
    pygame.display.quit()


def test_a_bad_expert_option_fails_when_the_sim_config_is_read() -> None:
    """Before any episode: the sim config's validation checks the expert's options, not only its name."""
    from mtlfd.sim.config import SimConfig

    with pytest.raises(ValueError, match=r"expert 'human' has no option 'version'; its options: record_hz"):
        SimConfig.from_mapping({"expert": {"type": "human", "version": 3}})
