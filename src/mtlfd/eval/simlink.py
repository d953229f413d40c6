"""The runner's one link to the simulator: envs, route shapes, per-step facts, overlays, pre-flight.

Everything the benchmark reads from ``mtlfd.sim`` goes through here, so a change in the env's
``info`` touches one file. Facts come from the env's ``info`` (events, true affordances, ego pose,
route completion) plus two things only the privileged world knows: the route's turns (to match a
task tier) and the signal state when the ego enters a junction (red-light infractions).

Our town has no static props; leaving the road (the env's ``offroad`` termination, i.e. mounting the
kerb) is the town's static collision and is scored as ``collision_static``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mtlfd.eval.metrics import StepFacts
from mtlfd.names import AFFORDANCES

_OPPOSITE = AFFORDANCES.index("opposite_lane_fraction")
_SIDEWALK = AFFORDANCES.index("sidewalk_fraction")
ENV_ID = "mtlfd/Town-v0"


def register() -> None:
    """Registers the gymnasium envs and the sim's built-in components (spawned workers lose both)."""
    from mtlfd.plugins import load_builtins
    from mtlfd.sim.env import register_envs

    register_envs()
    load_builtins("sim")


def make_env(sim_cfg: Mapping[str, Any]) -> Any:
    """``gymnasium.make("mtlfd/Town-v0", config=sim_cfg)`` (validated by the sim before anything runs)."""
    import gymnasium as gym

    register()
    return gym.make(ENV_ID, config=dict(sim_cfg), disable_env_checker=True)


def town_of(sim_cfg: Mapping[str, Any]) -> Any:
    """The (cached) :class:`~mtlfd.sim.town.Town` a sim config lays out, without building an env: its
    ``road_length_km`` scales a traffic tier's densities and its ``vehicle_capacity`` bounds them."""
    from mtlfd.sim.config import DEFAULT_TOWN, get_town

    return get_town(sim_cfg.get("town") or DEFAULT_TOWN)


def _turns(world: Any) -> int:
    from mtlfd.sim.town import LEFT, RIGHT

    return int(np.isin(world.town.turn[world.route.lanes], (LEFT, RIGHT)).sum())


def route_turns(env: Any) -> int:
    """Left/right turns on the env's current route (the shape a CoRL2017 task tier asks for)."""
    return _turns(env.unwrapped.world)


def route_turns_for_seed(env: Any, seed: int) -> int:
    """Left/right turns of the route ``env.reset(seed=seed)`` would drive, without resetting or rendering.

    The env's world is fully determined by its config and the seed, so building the world alone gives
    the same route (for traffic-free tiers this costs ~1 ms, against a rendered reset).
    """
    from mtlfd.sim.world import World

    return _turns(World(env.unwrapped.cfg, int(seed)))


def route_length_m(env: Any) -> float:
    """Metres from the start to the final goal."""
    return float(env.unwrapped.world.route.length_m)


def step_seconds(env: Any) -> float:
    """Simulated seconds per env step (one recorded frame: ``1 / record_hz``)."""
    return 1.0 / float(env.unwrapped.cfg.record_hz)


class StepTracker:
    """Turns each step's ``info`` into :class:`StepFacts` (distance, red lights need the previous step)."""

    def __init__(self, env: Any, info: Mapping[str, Any]) -> None:
        self.env = env.unwrapped
        self.dt = step_seconds(env)
        self._pose = np.asarray(info["privileged"]["ego_pose"], np.float64)
        self._lane = int(info["privileged"]["lane"])
        self._lights = np.array(self.env.world.lights)

    def _ran_red(self, lane: int) -> bool:
        """True when the ego just entered a junction connector whose movement had been red for a step.

        The connector's own state is the movement's signal (a protected left can be green while the
        straight head is red); one step of grace keeps a crossing at the yellow -> red edge legal.
        """
        from mtlfd.sim.state import RED

        world = self.env.world
        entered = (
            lane != self._lane and world.town.is_connector[lane] and not world.town.is_connector[self._lane]
        )
        return bool(entered and world.lights[lane] == RED and self._lights[lane] == RED)

    def facts(self, info: Mapping[str, Any]) -> StepFacts:
        """The step that produced ``info``."""
        events = info["events"]
        pose = np.asarray(info["privileged"]["ego_pose"], np.float64)
        lane = int(info["privileged"]["lane"])
        collision = events["collision"] or ("static" if events["offroad"] else None)
        facts = StepFacts(
            dt=self.dt,
            speed=float(pose[3]),
            distance=float(np.hypot(*(pose[:2] - self._pose[:2]))),
            opposite_lane_fraction=float(info["affordances"][_OPPOSITE]),
            sidewalk_fraction=float(info["affordances"][_SIDEWALK]),
            collision=collision,
            red_light=self._ran_red(lane),
            route_completion=float(info["route_completion"]),
            goal_reached=bool(events["goal"]),
        )
        self._pose, self._lane, self._lights = pose, lane, np.array(self.env.world.lights)
        return facts


def end_reason(info: Mapping[str, Any], terminated: bool) -> str:
    """``goal`` / ``collision`` / ``offroad`` / ``stuck`` / ``timeout`` (the env's time limit)."""
    return str(info.get("done_reason") or ("stuck" if terminated else "timeout"))


class StandTracker:
    """What held the ego through its current stand, step by step (it starts over whenever the ego moves).

    Each standing step is put down to :func:`mtlfd.sim.affordances.stand_cause` (``green_light`` is
    the stall no expert makes). A stand that ends an episode ``stuck`` lasts ``stuck_s`` (90 s), long
    enough for the lights to cycle, so the last step's cause alone says little: the tracker keeps the
    seconds of each cause.
    """

    def __init__(self, env: Any) -> None:
        self.env = env.unwrapped
        self.dt = step_seconds(env)
        self.seconds: dict[str, float] = {}

    def update(self) -> None:
        """Books the step just taken."""
        from mtlfd.sim.affordances import stand_cause

        cause = stand_cause(self.env.world)
        if cause == "moving":
            self.seconds = {}
        else:
            self.seconds[cause] = self.seconds.get(cause, 0.0) + self.dt

    def facts(self, stuck: bool) -> dict[str, Any]:
        """The stand fields of an episode's row; empty (``""``, ``{}``, ``None``) unless it ended ``stuck``.

        For a ``stuck`` episode: its final stand's seconds by cause (``stuck_cause_s``), the cause that
        held it longest (``stuck_cause``), and whether a fresh expert put in the ego's place now would
        drive on, more throttle than brake (``stuck_expert_go``). A stand the expert would not keep
        is the policy's; one it would keep is the traffic's.
        """
        from mtlfd.names import BRAKE, THROTTLE
        from mtlfd.registries import EXPERTS

        if not stuck:
            return {"stuck_cause": "", "stuck_cause_s": {}, "stuck_expert_go": None}
        expert = EXPERTS.build(dict(self.env.cfg.expert))
        expert.reset()
        controls = np.asarray(expert(self.env.world))
        return {
            "stuck_cause": max(self.seconds, key=self.seconds.__getitem__) if self.seconds else "",
            "stuck_cause_s": {cause: round(s, 3) for cause, s in sorted(self.seconds.items())},
            "stuck_expert_go": bool(controls[THROTTLE] > controls[BRAKE]),
        }


class Overlay:
    """Renders one interpretability frame per step; beside a learned policy, a shadow expert's controls.

    The shadow expert only reads the world (it never drives), so the episode is unchanged.
    """

    def __init__(self, env: Any, policy: Any) -> None:
        from mtlfd.registries import EXPERTS

        self.env = env.unwrapped
        self.policy = policy
        self.shadow = None if _is_expert(policy) else EXPERTS.build(dict(self.env.cfg.expert))
        if self.shadow is not None:
            self.shadow.reset()

    def frame(self, obs: Mapping[str, Any], info: Mapping[str, Any], action: np.ndarray) -> np.ndarray:
        """The overlay of the observation the policy just acted on."""
        from mtlfd.overlay import FrameInfo, frame_info_from_output, render_frame

        truth = {
            "true_affordances": np.asarray(info["affordances"]),
            "affordance_mask": np.asarray(info["affordance_mask"]),
            "expert_controls": None if self.shadow is None else np.asarray(self.shadow(self.env.world)),
        }
        speed, command = float(np.asarray(obs["speed"]).reshape(-1)[0]), int(obs["command"])
        output = getattr(self.policy, "last_output", None)
        if output is None:
            return render_frame(FrameInfo(obs["rgb"], command, speed, np.asarray(action), **truth))
        return render_frame(frame_info_from_output(obs["rgb"], command, speed, output, **truth))


def _is_expert(policy: Any) -> bool:
    from mtlfd.eval.policy import ExpertPolicy

    return isinstance(policy, ExpertPolicy)


def preflight(policy_spec: Any, suite: Any) -> None:
    """Builds the policy and the first episode's env here, before any worker starts.

    So a missing or incompatible checkpoint (encoder / history / camera mismatch) or a bad sim config
    fails with one sentence instead of in every worker.
    """
    if len(suite) == 0:
        raise ValueError(f"suite '{suite.name}' has no episodes")
    policy = policy_spec.build()
    env = make_env(suite.episodes[0].sim)
    if hasattr(policy, "check_env"):
        policy.check_env(env)
    env.close()


def save_video(result: Any, folder: Path, suffix: str = ".gif") -> list[Path]:
    """Writes an episode's overlay frames to ``<folder>/<episode id>.gif``; returns the paths written."""
    from mtlfd.overlay import write_clip

    if not result.frames:
        return []
    name = str(result.row["id"]).replace("/", "_") + suffix
    return [write_clip(result.frames, Path(folder) / name, fps=6.0)]
