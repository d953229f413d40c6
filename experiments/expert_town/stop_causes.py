"""Where an expert episode of the benchmark spends its time: each frame's visible stop cause.

    .venv/bin/python experiments/expert_town/stop_causes.py --town train --traffic dense --seed 2
    .venv/bin/python experiments/expert_town/stop_causes.py --town heldout --traffic regular --seed 1 \\
        --suite town
    .venv/bin/python experiments/expert_town/stop_causes.py --suite town_full --town heldout2 --seed 100 \\
        --index 6    # the 7th episode of (heldout2, navigation_dynamic/dense, seed 100)

It drives one episode of a suite (``conf/suite/<suite>.yaml``; task ``navigation_dynamic`` unless
``--task``) with the expert through :func:`mtlfd.eval.runner.run_episode`, the same episode
``mtlfd-evaluate suite=<suite> policy=expert 'suite.seeds=[SEED]' suite.episodes=<INDEX + 1>`` drives
last, and counts every frame by :func:`mtlfd.sim.affordances.stop_reason` (``moving`` when not stopped). It
also reports the NPCs' mean speed as a share of their lane's limit: in a jam the traffic, not the
expert, sets the pace. This is how the expert's town-suite timeouts (``experiments/expert_town``) were traced.
"""

from __future__ import annotations

import argparse
import os
from collections import Counter
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mtlfd.eval import simlink
from mtlfd.eval.policy import ExpertPolicy
from mtlfd.eval.runner import run_episode
from mtlfd.paths import config_dir
from mtlfd.registries import SUITES
from mtlfd.sim.affordances import STOP_REASONS, stop_reason


class CountingExpert(ExpertPolicy):
    """The expert, counting the stop cause and the NPCs' relative speed of every frame it drives."""

    def reset(self, env: Any = None) -> None:
        super().reset(env)
        self.causes: Counter[str] = Counter()
        self.npc_speed_share: list[float] = []

    def act(self, obs: Any) -> np.ndarray:
        world = self._env.world
        self.causes[STOP_REASONS[stop_reason(world)]] += 1
        traffic = world.traffic
        if traffic.n:  # index 0 is the ego
            limit = np.maximum(world.town.speed_limit[traffic.lane[1:]], 1.0)
            self.npc_speed_share.append(float(np.mean(traffic.v[1:] / limit)))
        return super().act(obs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="town")
    parser.add_argument("--town", default="train", help="the suite's town label (train / heldout)")
    parser.add_argument("--task", default="navigation_dynamic")
    parser.add_argument("--traffic", default="dense")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    parser.add_argument("--index", type=int, default=0, help="the episode's index within its seed (e<INDEX>)")
    args = parser.parse_args()
    if args.index < 0:
        parser.error(f"--index must be >= 0, got {args.index}")
    overrides = [
        f"suite={args.suite}",
        f"suite.seeds=[{args.seed}]",
        f"suite.episodes={args.index + 1}",
        f"suite.cells=[[{args.task},{args.traffic}]]",
        "paths.output_dir=/tmp/mtlfd-stop-causes",
    ]
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("evaluate", overrides=overrides), resolve=True)
    suite = SUITES.build(cfg["suite"], sim={**cfg["sim"], "render": False})
    spec = next((s for s in suite.episodes if s.town == args.town and s.index == args.index), None)
    if spec is None:
        parser.error(f"suite '{args.suite}' has no town '{args.town}'")
    env = simlink.make_env(spec.sim)
    policy = CountingExpert()
    row = run_episode(policy, spec, env).row
    frames = sum(policy.causes.values())
    print(
        f"{spec.id}: {row['end_reason']}, route {row['route_m']:.0f} m, limit {row['timeout_s']:.0f} s, "
        f"route completion {row['route_completion']:.2f}"
    )
    print(f"frames by stop cause ({frames} frames): {dict(policy.causes.most_common())}")
    share = policy.npc_speed_share
    print(f"NPC mean speed / limit: {np.mean(share):.2f}" if share else "NPC mean speed / limit: no NPCs")


if __name__ == "__main__":
    main()
