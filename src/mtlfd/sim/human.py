"""A human driver at the keyboard (or a gamepad via ``pygame.joystick``), producing the expert's controls.

Registered as expert ``human`` so that ``expert: {type: human}`` records a person's demonstrations,
as in the paper. Keys: arrows or WASD; steering ramps towards full lock at ``steer_rate`` per second
while a key is held and re-centres at ``centre_rate`` when released (a keyboard has no analogue
wheel); up/W = full throttle, down/S = full brake. A connected gamepad overrides the keys: left stick
x = steer, right trigger = throttle, left trigger = brake.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mtlfd.registries import EXPERTS

#: Logical keys -> pygame key names.
KEYS: dict[str, tuple[str, ...]] = {
    "left": ("left", "a"),
    "right": ("right", "d"),
    "throttle": ("up", "w"),
    "brake": ("down", "s"),
}


def controls_from_keys(
    pressed: Mapping[str, bool],
    previous_steer: float,
    dt: float,
    steer_rate: float = 2.0,
    centre_rate: float = 3.0,
) -> np.ndarray:
    """(steer, throttle, brake) float32 from logical keys held for ``dt`` seconds.

    Args:
        pressed: logical key ("left", "right", "throttle", "brake") -> held.
        previous_steer: the steer of the last call, in [-1, 1].
        dt: seconds since the last call.
        steer_rate: steer units per second while a steering key is held.
        centre_rate: steer units per second back towards 0 when none is.
    """
    direction = float(pressed.get("right", False)) - float(pressed.get("left", False))
    if direction:
        steer = previous_steer + direction * steer_rate * dt
    else:
        steer = previous_steer - np.sign(previous_steer) * min(abs(previous_steer), centre_rate * dt)
    throttle = 1.0 if pressed.get("throttle", False) else 0.0
    brake = 1.0 if pressed.get("brake", False) else 0.0
    return np.array([np.clip(steer, -1.0, 1.0), throttle, brake], np.float32)


def controls_from_gamepad(axes: list[float]) -> np.ndarray:
    """(steer, throttle, brake) from gamepad axes [lx, ly, left trigger, rx, ry, right trigger].

    Triggers rest at -1 and are pressed at +1 (SDL's convention).
    """
    steer = axes[0] if len(axes) > 0 else 0.0
    brake = 0.5 * (axes[2] + 1.0) if len(axes) > 2 else 0.0
    throttle = 0.5 * (axes[5] + 1.0) if len(axes) > 5 else 0.0
    return np.clip(np.array([steer, throttle, brake], np.float32), [-1.0, 0.0, 0.0], 1.0).astype(np.float32)


class HumanDriver:
    """Reads pygame input each call; needs a pygame window with focus (e.g. one showing the camera).

    Args:
        record_hz: how often it is called (sets the steering ramp per call).
    """

    def __init__(self, record_hz: float = 6.0) -> None:
        import pygame

        self._pg = pygame
        pygame.init()
        if pygame.display.get_surface() is None:
            pygame.display.set_mode((320, 180))
            pygame.display.set_caption("mtlfd: drive with arrows / WASD")
        pygame.joystick.init()
        self._pad = pygame.joystick.Joystick(0) if pygame.joystick.get_count() else None
        self.dt = 1.0 / record_hz
        self.reset()

    def reset(self) -> None:
        """Centres the wheel."""
        self._steer = 0.0

    def __call__(self, world: object) -> np.ndarray:
        """The person's controls now (the world is ignored: the person sees the screen)."""
        pg = self._pg
        pg.event.pump()
        if self._pad is not None:
            axes = [self._pad.get_axis(i) for i in range(self._pad.get_numaxes())]
            return controls_from_gamepad(axes)
        held = pg.key.get_pressed()
        pressed = {name: any(held[pg.key.key_code(k)] for k in keys) for name, keys in KEYS.items()}
        controls = controls_from_keys(pressed, self._steer, self.dt)
        self._steer = float(controls[0])
        return controls


EXPERTS.register("human", HumanDriver)
