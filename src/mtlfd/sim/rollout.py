"""Expert demonstrations: one :class:`StepRecord` per recorded frame, for the dataset writer.

At every recorded frame (``record_hz``, paper: 6 Hz) the expert reads the privileged world and
returns the clean controls (the label); the noise injector perturbs them into the executed controls,
which the env then holds for ``sim_hz / record_hz`` physics sub-steps. The record carries the
observation the expert acted on -- i.e. the state *before* the action.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from mtlfd.registries import EXPERTS
from mtlfd.sim.affordances import stop_reason
from mtlfd.sim.config import SimConfig
from mtlfd.sim.env import TownEnv
from mtlfd.sim.noise import DartNoise
from mtlfd.sim.world import World

#: Rows of :attr:`StepRecord.agents`.
MAX_AGENTS = 48
#: ``agents[:, 0]`` kinds.
AGENT_NONE, AGENT_VEHICLE, AGENT_PEDESTRIAN = 0, 1, 2


@dataclass
class StepRecord:
    """One recorded frame (units: metres, m/s, radians, seconds; frame as in ``mtlfd.sim.state``).

    Attributes:
        rgb: (H, W, 3) uint8 front camera; bev: (h, w, 3) uint8 bird's-eye view.
        speed: ego m/s. command: index into ``names.COMMANDS``.
        controls: (3,) float32 clean expert (steer, throttle, brake) -- the label.
        executed: (3,) float32 controls actually applied (with noise). noise: True while noise is active.
        affordances: (A,) float32 raw units; affordance_mask: (A,) bool (True = something is there).
        ego_pose: (4,) float32 (x, y, heading, speed).
        lane_offset: metres from the own lane's centre, + right.
        yaw_rate: rad/s, + right.
        in_junction: True on a junction connector.
        manoeuvre: the expert's lane manoeuvre behind ``controls`` (index into ``names.MANOEUVRES``;
            0 = keep lane for drivers without one, e.g. the human).
        stop_reason: why the ego stands still (index into ``names.STOP_REASONS``, 0 = moving).
        agents: (48, 6) float32 nearest agents, rows [kind, x, y, heading, speed, length] with kind 0 none /
            1 vehicle / 2 pedestrian.
        time: seconds since the episode start.
        done_reason: "" except on the last record: goal / collision / offroad / stuck / timeout.
    """

    rgb: np.ndarray
    bev: np.ndarray
    speed: float
    command: int
    controls: np.ndarray
    executed: np.ndarray
    noise: bool
    affordances: np.ndarray
    affordance_mask: np.ndarray
    ego_pose: np.ndarray
    lane_offset: float
    yaw_rate: float
    in_junction: bool
    agents: np.ndarray
    time: float
    manoeuvre: int = 0
    stop_reason: int = 0
    done_reason: str = ""


class Actor(Protocol):
    """Decides what the car executes at each recorded frame, given the expert's clean action (the label).

    The default actor is the DART noise injector (:class:`DartActor`); DAgger's actor lets a learned
    policy drive instead (``mtlfd.dagger.actor``). Either way the record's label stays the expert's
    clean action, so every source writes the same dataset schema through the same annotators.
    """

    def reset(self, env: TownEnv, seed: int) -> None:
        """Called once per episode, after the env reset and before the first frame."""

    def __call__(
        self, obs: Mapping[str, Any], clean: np.ndarray, world: World, dt: float
    ) -> tuple[np.ndarray, bool]:
        """Returns ``(executed (3,) float32, flag)``; ``flag`` is stored as the frame's ``noise`` array:
        True where what ran differs from the label (noise, or the policy in control)."""


class DartActor:
    """The expert's clean action perturbed by DART-style temporal noise (the demonstration default)."""

    def __init__(self, noise: Any) -> None:
        self.params = noise
        self.noise: DartNoise | None = None

    def reset(self, env: TownEnv, seed: int) -> None:
        """A fresh noise stream per episode, a pure function of the seed."""
        self.noise = DartNoise(self.params, np.random.default_rng([seed, 7]))

    def __call__(
        self, obs: Mapping[str, Any], clean: np.ndarray, world: World, dt: float
    ) -> tuple[np.ndarray, bool]:
        """The noisy executed controls and whether noise is active."""
        return self.noise(clean, dt)


def nearest_agents(world: World, k: int = MAX_AGENTS) -> np.ndarray:
    """(k, 6) float32 rows of the ``k`` vehicles / pedestrians nearest the ego, nearest first, zero-padded."""
    snap = world.snapshot()
    out = np.zeros((k, 6), np.float32)
    rows = []
    for kind, agents in ((1, snap.vehicles), (2, snap.pedestrians)):
        if len(agents):
            kinds = np.full(len(agents), kind, np.float64)
            rows.append(
                np.column_stack([kinds, agents.position, agents.heading, agents.speed, agents.length])
            )
    if not rows:
        return out
    table = np.concatenate(rows)
    dist = np.linalg.norm(table[:, 1:3] - world.ego.position, axis=1)
    nearest = table[np.argsort(dist, kind="stable")[:k]]
    out[: len(nearest)] = nearest
    return out


class Demonstrator:
    """One expert episode, iterable as :class:`StepRecord` s; ``world`` / ``expert`` stay inspectable (stats).

    Args:
        sim_cfg: the sim config (``expert``, ``noise`` and ``sensors`` included), validated first.
        seed: episode seed; world, noise and everything derived are a pure function of it.
        max_frames: stop after this many frames (the last then has ``done_reason="timeout"``).
        actor: what the car executes (default: :class:`DartActor` with the config's noise).

    Raises:
        ValueError: on a bad config or ``max_frames < 1``, before anything is simulated.
    """

    def __init__(
        self,
        sim_cfg: Mapping[str, Any] | SimConfig,
        seed: int,
        max_frames: int | None = None,
        actor: Actor | None = None,
    ) -> None:
        self.cfg = sim_cfg if isinstance(sim_cfg, SimConfig) else SimConfig.from_mapping(sim_cfg)
        if max_frames is not None and max_frames < 1:
            raise ValueError(f"max_frames must be >= 1 or None, got {max_frames}")
        self.seed, self.max_frames = seed, max_frames
        self.expert = EXPERTS.build(self.cfg.expert)
        self.env = TownEnv(self.cfg)
        self.actor = actor if actor is not None else DartActor(self.cfg.noise)
        self.info: dict[str, Any] = {}

    @property
    def world(self) -> World:
        """The privileged world of the running episode."""
        return self.env.world

    def __iter__(self) -> Iterator[StepRecord]:
        env, cfg = self.env, self.cfg
        obs, info = env.reset(seed=self.seed)
        self.expert.reset()
        frame, dt = 0, 1.0 / cfg.record_hz
        self.actor.reset(env, self.seed)
        while True:
            world = self.world
            clean = np.asarray(self.expert(world), np.float32)
            executed, noisy = self.actor(obs, clean, world, dt)
            record = StepRecord(
                rgb=obs["rgb"],
                bev=env.render_sensor("bev") if "bev" in env.sensors else np.zeros((1, 1, 3), np.uint8),
                speed=float(obs["speed"][0]),
                command=int(obs["command"]),
                controls=clean,
                executed=executed,
                noise=noisy,
                affordances=info["affordances"],
                affordance_mask=info["affordance_mask"],
                ego_pose=info["privileged"]["ego_pose"],
                lane_offset=float(world.lateral),
                yaw_rate=float(world.ego.yaw_rate),
                in_junction=world.in_junction,
                agents=nearest_agents(world),
                time=float(world.time),
                manoeuvre=int(getattr(self.expert, "manoeuvre", 0)),
                stop_reason=stop_reason(world),
            )
            obs, _, terminated, truncated, info = env.step(executed)
            self.info = info
            frame += 1
            if terminated or truncated or (self.max_frames is not None and frame >= self.max_frames):
                record.done_reason = info["done_reason"] or "timeout"
                yield record
                return
            yield record


def demonstrate(
    sim_cfg: Mapping[str, Any] | SimConfig,
    seed: int,
    max_frames: int | None = None,
    actor: Actor | None = None,
) -> Iterator[StepRecord]:
    """Runs one episode labelled by the expert and yields its recorded frames (see :class:`Demonstrator`).

    Raises:
        ValueError: on a bad config or ``max_frames < 1``, before anything is simulated.
    """
    return iter(Demonstrator(sim_cfg, seed, max_frames, actor))
