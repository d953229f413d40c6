"""The gymnasium environment ``mtlfd/Town-v0`` (and ``mtlfd/TownTiny-v0``) around :class:`World`.

* observation: ``Dict(rgb=Box(0, 255, (H, W, 3), uint8), speed=Box(0, inf, (1,), float32),
  command=Discrete(4))`` -- the current front-camera frame, m/s, and the route command
  (``observe=["rgb", "bev"]`` adds the bird's-eye view, ``bev=Box(0, 255, (h, w, 3), uint8)``);
* action: ``Box([-1, 0, 0], [1, 1, 1])`` = (steer, throttle, brake), held for ``sim_hz / record_hz``
  physics sub-steps;
* reward: metres of route progress in the step, -10 on a collision or leaving the road;
* terminated on collision, off-road, final goal, or standing still for ``stuck_s``; truncated at
  ``max_time_s``;
* ``info``: ``affordances`` (A,), ``affordance_mask`` (A,) (A = ``len(names.AFFORDANCES)``),
  ``privileged`` (ego pose, lane, route progress, NPC and pedestrian arrays), ``events``,
  ``route_completion``, ``done_reason``.

``env.unwrapped.world`` is the privileged world (what the expert reads). With ``render: false`` the
cameras are skipped and ``rgb`` is black (fast statistics runs).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mtlfd.names import COMMANDS
from mtlfd.registries import SENSORS
from mtlfd.sim.affordances import affordances
from mtlfd.sim.config import SimConfig, get_raster
from mtlfd.sim.registration import ENV_IDS, register_envs
from mtlfd.sim.world import World

__all__ = ["ENV_IDS", "TownEnv", "register_envs"]


class TownEnv(gym.Env):
    """The town as a gymnasium environment.

    Args:
        config: a sim config mapping (see ``conf/sim/default.yaml``) or a :class:`SimConfig`.
        render_mode: only ``"rgb_array"`` (the bird's-eye view if configured, else the front camera).
        observe: the camera sensors whose frames the observation holds, by sensor name (default
            ``("rgb",)``); ``("rgb", "bev")`` adds the bird's-eye view as ``obs["bev"]``, e.g.
            ``gym.make("mtlfd/Town-v0", observe=["rgb", "bev"])``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 6}  # noqa: RUF012  (gymnasium convention)

    def __init__(
        self,
        config: Mapping[str, Any] | SimConfig | None = None,
        render_mode: str | None = "rgb_array",
        observe: Sequence[str] = ("rgb",),
    ) -> None:
        self.cfg = config if isinstance(config, SimConfig) else SimConfig.from_mapping(config)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.sensors = {name: SENSORS.build(sensor) for name, sensor in self.cfg.sensors.items()}
        self.metadata = {**self.metadata, "render_fps": self.cfg.record_hz}
        self.observe = tuple(dict.fromkeys(["rgb", *observe]))  # rgb always, first
        unknown = [name for name in self.observe if name not in self.sensors]
        if unknown:
            raise ValueError(
                f"observe={list(observe)} names sensors {unknown} that the sim config does not have; "
                f"configured sensors: {', '.join(self.sensors)}"
            )
        self.observation_space = spaces.Dict(
            {
                **{
                    name: spaces.Box(0, 255, (*self.sensors[name].shape[:2], 3), np.uint8)
                    for name in self.observe
                },
                "speed": spaces.Box(0.0, np.inf, (1,), np.float32),
                "command": spaces.Discrete(len(COMMANDS)),
            }
        )
        self.action_space = spaces.Box(
            np.array([-1, 0, 0], np.float32), np.array([1, 1, 1], np.float32), dtype=np.float32
        )
        self.world: World | None = None
        self._raster = get_raster(self.cfg.town) if self.cfg.render else None

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Starts a new episode, fully determined by ``seed`` (drawn from the env's RNG if None)."""
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.world = World(self.cfg, episode_seed)
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """Holds ``action`` for one recorded frame's worth of physics sub-steps."""
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        action = np.clip(np.asarray(action, np.float32), self.action_space.low, self.action_space.high)
        world = self.world
        before = world.route_s
        dt = 1.0 / self.cfg.sim_hz
        for _ in range(self.cfg.substeps):
            events = world.step(action, dt)
            if events.done_reason:
                break
        terminated = bool(events.done_reason)
        truncated = not terminated and world.time >= self.cfg.max_time_s - 1e-9
        reward = float(world.route_s - before) - (10.0 if events.collision or events.offroad else 0.0)
        return self._observation(), reward, terminated, truncated, self._info(truncated)

    def render_sensor(self, name: str) -> np.ndarray:
        """(H, W, 3) uint8 frame of sensor ``name`` for the current state (black when ``render`` is off)."""
        sensor = self.sensors[name]
        if self._raster is None or self.world is None:
            return np.zeros((*sensor.shape[:2], 3), np.uint8)
        return sensor.render(self._raster, self.world.snapshot())

    def render(self) -> np.ndarray | None:
        """The bird's-eye view (or the front camera when no ``bev`` sensor is configured)."""
        if self.render_mode is None:
            return None
        return self.render_sensor("bev" if "bev" in self.sensors else "rgb")

    def _observation(self) -> dict[str, Any]:
        world = self.world
        return {
            **{name: self.render_sensor(name) for name in self.observe},
            "speed": np.array([world.ego.speed], np.float32),
            "command": int(world.command()),
        }

    def _info(self, truncated: bool = False) -> dict[str, Any]:
        world = self.world
        values, mask = affordances(world)
        events = world.events
        snap = world.snapshot()
        reason = events.done_reason or ("timeout" if truncated else "")
        return {
            "affordances": values,
            "affordance_mask": mask,
            "privileged": {
                "ego_pose": np.array(
                    [world.ego.x, world.ego.y, world.ego.heading, world.ego.speed], np.float32
                ),
                "lane": world.lane,
                "lane_offset": world.lateral,
                "route_s": world.route_s,
                "route_length": world.route.length_m,
                "vehicles": _arrays(snap.vehicles),
                "pedestrians": _arrays(snap.pedestrians),
                "lights": _arrays(snap.lights),
            },
            "events": {
                "collision": events.collision,
                "offroad": events.offroad,
                "goal": events.goal,
                "stuck": events.stuck,
            },
            "route_completion": world.route_completion,
            "done_reason": reason,
        }


def _arrays(value: object) -> dict[str, np.ndarray]:
    """A snapshot dataclass as a dict of fresh array copies (infos must not share memory across calls)."""
    return {name: np.array(array, copy=True) for name, array in vars(value).items()}
