"""DAgger's actor: the learned policy drives, the expert labels, and takes over where a rollout goes bad.

At every recorded frame the policy sees the camera observation (its frame history stays continuous
whoever drives) and proposes controls. With probability ``beta`` the expert's clean action is executed
instead (Ross et al., 2011: beta_0 = 1 is pure demonstration, beta = 0 pure on-policy). The recorded
label is always the expert's clean action, whatever was executed; the policy's proposal is kept for
every frame too, so its disagreement with the expert is known where the expert drove as well.

Safety (SafeDAgger-style, Zhang & Cho 2017): a rollout that has drifted out of its lane, stalls
where the expert would drive, or (optionally) keeps rolling where the expert brakes hard gains
nothing by continuing in that state, and an episode that ends at the first mistake only teaches the
first mistake. So instead of ending the episode, the expert takes over for ``takeover_s``
simulated seconds and then hands back; those recovery frames are exactly the states behaviour
cloning never sees. Collisions and leaving the road still end the episode (the
env terminates it), since nothing after a crash is a state worth learning from.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from mtlfd.names import BRAKE, THROTTLE


@dataclass(frozen=True)
class Safety:
    """When the expert takes the wheel from the policy.

    Attributes:
        max_lateral_m: the policy has drifted this far (m) from its lane's centre (a lane is 3.5 m wide,
            the car 2 m: beyond ~1 m a wheel is over the line).
        stall_s: the policy has stood still (< ``stall_speed_ms``) this long while the expert's
            throttle was above ``go_throttle``: the "car never starts" failure.
        stall_speed_ms: m/s below which the car counts as standing.
        go_throttle: expert throttle above which the expert would be driving.
        takeover_s: how long (simulated s) the expert then drives before handing back.
        brake_gap: the expert's brake has exceeded the policy's by this much for ``brake_s`` while the
            car moves: the policy is about to rear-end a queue or enter a junction it must yield at
            (the traffic cell's collisions). ``None`` (the default) disables the rule.
        brake_s: how long the brake gap must last (s), so one late frame is not a takeover.
    """

    max_lateral_m: float = 1.0
    stall_s: float = 2.0
    stall_speed_ms: float = 0.5
    go_throttle: float = 0.2
    takeover_s: float = 3.0
    brake_gap: float | None = None
    brake_s: float = 0.5

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if key == "brake_gap" and value is None:
                continue
            if not value > 0:  # also rejects NaN
                raise ValueError(f"dagger.safety.{key} must be > 0, got {value}")
        if self.brake_gap is not None and self.brake_gap > 1:
            raise ValueError(
                f"dagger.safety.brake_gap must be in (0, 1] (brakes are in [0, 1]), got {self.brake_gap}"
            )


class MixingActor:
    """Executes the policy's controls, or with probability ``beta`` (and during takeovers) the expert's.

    Args:
        policy: an object with ``reset(env)`` and ``act(obs) -> (3,)`` controls (e.g. ``Policy``).
        beta: probability that a frame executes the expert's clean action, in [0, 1].
        safety: the takeover rules (``None`` disables takeovers).
        rng_seed: seeds the beta coin flips, so an episode is reproducible from its seed.

    Attributes:
        stats: per-episode counts, stored in the episode's attributes: ``policy_frames``,
            ``expert_frames``, ``takeovers`` and ``takeover_reasons``.
        proposals: the policy's proposed (3,) controls of every frame of the episode, whoever drove
            (stored with the rollout, :data:`mtlfd.dagger.collect.POLICY_CONTROLS`).
    """

    def __init__(self, policy: Any, beta: float, safety: Safety | None = None, rng_seed: int = 0) -> None:
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got {beta}")
        self.policy, self.beta, self.safety, self.rng_seed = policy, float(beta), safety, rng_seed
        self.stats: dict[str, Any] = {}
        self.proposals: list[np.ndarray] = []

    def reset(self, env: Any, seed: int) -> None:
        """Starts an episode: fresh policy history, coin flips seeded by the episode seed."""
        self.policy.reset(env)
        self.rng = np.random.default_rng([int(seed), self.rng_seed, 11])
        self.takeover_left_s = 0.0
        self.stalled_s = 0.0
        self.late_brake_s = 0.0
        self.stats = {"policy_frames": 0, "expert_frames": 0, "takeovers": 0, "takeover_reasons": {}}
        self.proposals = []

    def _takeover_reason(self, clean: np.ndarray, proposed: np.ndarray, world: Any, dt: float) -> str | None:
        """Why the expert should take the wheel now (``None``: the policy keeps driving)."""
        rules = self.safety
        if rules is None:
            return None
        if abs(float(world.lateral)) > rules.max_lateral_m:
            return "off_lane"
        wants_to_go = float(clean[THROTTLE]) > rules.go_throttle
        standing = float(world.ego.speed) < rules.stall_speed_ms
        self.stalled_s = self.stalled_s + dt if (standing and wants_to_go) else 0.0
        if self.stalled_s >= rules.stall_s:
            return "stall"
        if rules.brake_gap is not None:
            late = not standing and float(clean[BRAKE] - proposed[BRAKE]) >= rules.brake_gap
            self.late_brake_s = self.late_brake_s + dt if late else 0.0
            if self.late_brake_s >= rules.brake_s - 1e-9:
                return "late_brake"
        return None

    def __call__(
        self, obs: Mapping[str, Any], clean: np.ndarray, world: Any, dt: float
    ) -> tuple[np.ndarray, bool]:
        """The executed controls and True when they are the policy's (stored as the frame's ``noise``)."""
        proposed = np.asarray(self.policy.act(obs), np.float32)  # always: keeps the frame history whole
        self.proposals.append(proposed)
        expert_turn = self.rng.random() < self.beta
        if self.takeover_left_s > 0.0:
            self.takeover_left_s -= dt
            expert_turn = True
        elif not expert_turn:
            reason = self._takeover_reason(clean, proposed, world, dt)
            if reason is not None:
                self.stats["takeovers"] += 1
                reasons = self.stats["takeover_reasons"]
                reasons[reason] = reasons.get(reason, 0) + 1
                self.takeover_left_s = self.safety.takeover_s - dt
                self.stalled_s = self.late_brake_s = 0.0
                expert_turn = True
        self.stats["expert_frames" if expert_turn else "policy_frames"] += 1
        if expert_turn:
            return np.asarray(clean, np.float32).copy(), False
        return proposed, True
