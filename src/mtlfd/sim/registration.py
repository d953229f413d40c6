"""The gymnasium ids of mtlfd and their registration, importable without the simulator itself.

``import mtlfd`` calls :func:`register_envs`, the way ``import highway_env`` registers highway-env's
ids, so ``gym.make("mtlfd/Town-v0")`` works after ``import mtlfd`` (or ``gym.register_envs(mtlfd)``).
The entry point is a string: gymnasium imports :mod:`mtlfd.sim.env` (and with it highway-env) only
when an env is made, so ``import mtlfd`` stays light. gymnasium 1.x no longer reads the
``gymnasium.envs`` entry-point group, so there is no entry point to declare.
"""

from __future__ import annotations

from typing import Any

#: id -> sim config overrides of that env (``{}`` = ``conf/sim/default.yaml``'s defaults).
ENV_IDS: dict[str, dict[str, Any]] = {
    "mtlfd/Town-v0": {},
    "mtlfd/TownTiny-v0": {
        "town": {"type": "grid", "seed": 0, "nx": 3, "ny": 2, "block_length": 80.0},
        "n_vehicles": 8,
        "n_pedestrians": 10,
        "max_time_s": 90.0,
        "n_goals": 1,
    },
}

ENTRY_POINT = "mtlfd.sim.env:TownEnv"


def register_envs() -> None:
    """Registers every id in :data:`ENV_IDS` with gymnasium (idempotent; call again in spawned workers)."""
    from gymnasium.envs.registration import register, registry

    for env_id, config in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, kwargs={"config": config})
