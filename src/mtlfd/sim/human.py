"""A human driver at the keyboard (or a gamepad via ``pygame.joystick``), producing the expert's controls.

Registered as expert ``human`` so that ``expert: {type: human}`` records a person's demonstrations,
as in the paper. Keys: arrows or WASD; steering ramps towards full lock at ``steer_rate`` per second
while a key is held and re-centres at ``centre_rate`` when released (a keyboard has no analogue
wheel); up/W = full throttle, down/S = full brake. A connected gamepad overrides the keys: left stick
x = steer, right trigger = throttle, left trigger = brake.

The window shows what the dataset records: the ego's front camera (``sim.sensors.rgb``), scaled up,
with the speed and the route command; each call waits until 1 / ``record_hz`` seconds have passed
since the last, so the person drives in real time and every recorded frame is one decision::

    mtlfd-generate sim=tiny 'sim.expert={type: human}' sim.noise.enabled=false episodes=1 workers=1
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np

from mtlfd.names import COMMANDS
from mtlfd.registries import EXPERTS, SENSORS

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
    """Shows the front camera in a pygame window and reads the person's input each call.

    Args:
        record_hz: how often it is called (sets the steering ramp per call and the real-time pacing).
        scale: window pixels per camera pixel.
        realtime: wait so that calls are 1 / ``record_hz`` apart (off for scripted tests).
    """

    def __init__(self, record_hz: float = 6.0, scale: int = 3, realtime: bool = True) -> None:
        import pygame

        if record_hz <= 0 or scale < 1:
            raise ValueError(f"human driver needs record_hz > 0 and scale >= 1, got {record_hz}, {scale}")
        self._pg = pygame
        pygame.display.init()  # not pygame.init(): no audio device is needed
        pygame.font.init()
        pygame.joystick.init()
        self._pad = pygame.joystick.Joystick(0) if pygame.joystick.get_count() else None
        self.dt, self.scale, self.realtime = 1.0 / record_hz, int(scale), bool(realtime)
        self._camera: object | None = None
        self._font = None
        self.reset()

    def reset(self) -> None:
        """Centres the wheel (and restarts the pacing clock)."""
        self._steer = 0.0
        self._last_call: float | None = None

    def show(self, world: object) -> np.ndarray:
        """Renders the ego's front camera from ``world`` into the window; returns the (H, W, 3) frame."""
        from mtlfd.sim.config import get_raster

        pg, cfg = self._pg, world.cfg
        if self._camera is None:
            self._camera = SENSORS.build(dict(cfg.sensors["rgb"]))
        frame = self._camera.render(get_raster(cfg.town), world.snapshot())
        height, width = frame.shape[:2]
        size = (width * self.scale, height * self.scale)
        window = pg.display.get_surface()
        if window is None or window.get_size() != size:
            window = pg.display.set_mode(size)
            pg.display.set_caption("mtlfd: drive with arrows / WASD (or a gamepad)")
        picture = pg.image.frombuffer(np.ascontiguousarray(frame).tobytes(), (width, height), "RGB")
        window.blit(pg.transform.scale(picture, size), (0, 0))
        self._font = self._font or pg.font.Font(None, 12 * self.scale)
        hud = f"{3.6 * world.ego.speed:4.0f} km/h  {COMMANDS[int(world.command())]}"
        window.blit(self._font.render(hud, True, (255, 255, 255), (0, 0, 0)), (4, 4))
        pg.display.flip()
        return frame

    def _pace(self) -> None:
        """Sleeps until 1 / record_hz has passed since the last call."""
        now = time.monotonic()
        if self.realtime and self._last_call is not None:
            time.sleep(max(0.0, self._last_call + self.dt - now))
        self._last_call = time.monotonic()

    def __call__(self, world: object) -> np.ndarray:
        """Shows the camera, waits for the frame's time, then returns the person's controls."""
        self.show(world)
        self._pace()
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
