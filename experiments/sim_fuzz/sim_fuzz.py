"""Simulator fuzzing: expert-driven episodes over random seeds and config ranges, counting failures.

Each episode composes ``conf/sim/tiny.yaml`` through Hydra, applies randomly sampled overrides (town
size and block length, traffic and pedestrian densities, DART noise on/off and its ranges, the front
camera's size and field of view), validates the result with ``SimConfig.from_mapping`` and records a
short episode with ``record_episode`` (the generator's one recording path, primitives annotator on).
It counts exceptions (with the seed and config that raised) and non-finite values in every float
array of the episode (observations and labels alike)::

    OMP_NUM_THREADS=1 python experiments/sim_fuzz/sim_fuzz.py                 # 1000 episodes
    OMP_NUM_THREADS=1 python experiments/sim_fuzz/sim_fuzz.py --episodes 150  # a few minutes on 1 core

writes ``experiments/sim_fuzz/results/sim_fuzz.{json,md}`` (``--out`` moves them) and exits 1 when
anything failed.
Only values ``SimConfig`` accepts are sampled (see :func:`sample_overrides`), so a config rejection is
itself a finding: it is counted as an exception at stage ``config``.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import sys
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent

#: The sampled ranges (inclusive). Noise ranges stay inside NoiseParams' rule 0 <= lo <= hi (and a
#: steer / pedal offset below 1, the control range); fov inside (0, 180) degrees.
RANGES: dict[str, tuple[float, float]] = {
    "nx": (2, 5),  # with ny: 2x2 is rejected by build_grid_town (one loop), so resampled
    "ny": (2, 5),
    "block_length": (60.0, 160.0),  # m; build_grid_town needs >= ~2 * junction half-width + 20 m
    "n_vehicles": (0, 60),  # capped further by the town's spawn capacity
    "n_pedestrians": (0, 60),
    "width": (32, 160),  # px
    "height": (18, 90),  # px
    "fov_deg": (60.0, 120.0),
    "onset_rate": (0.0, 0.4),  # events / s
    "duration_s": (0.1, 3.0),  # s
    "steer_magnitude": (0.0, 0.6),
    "pedal_magnitude": (0.0, 0.8),
    "max_frames": (20, 40),
}


def base_sim_cfg() -> dict[str, Any]:
    """``conf/sim/tiny.yaml`` composed through Hydra (the generator's config tree), as a plain dict."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from mtlfd.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("generate", overrides=["sim=tiny"])
    return OmegaConf.to_container(cfg.sim, resolve=True)


def _range(rng: np.random.Generator, name: str, low: float | None = None, high: float | None = None) -> tuple:
    """A sorted ``(lo, hi)`` pair drawn uniformly inside ``RANGES[name]``."""
    a, b = RANGES[name]
    lo, hi = sorted(rng.uniform(low if low is not None else a, high if high is not None else b, 2))
    return round(float(lo), 4), round(float(hi), 4)


def _int(rng: np.random.Generator, name: str, high: int | None = None) -> int:
    a, b = RANGES[name]
    return int(rng.integers(int(a), int(b if high is None else min(b, high)) + 1))


def sample_overrides(rng: np.random.Generator) -> dict[str, Any]:
    """One random set of sim config overrides, all inside what :class:`SimConfig` accepts."""
    from mtlfd.sim.config import get_town

    nx = _int(rng, "nx")
    ny = _int(rng, "ny") if nx > 2 else int(rng.integers(3, int(RANGES["ny"][1]) + 1))  # 2x2: one loop
    town = {
        "nx": nx,
        "ny": ny,
        "block_length": round(float(rng.uniform(*RANGES["block_length"])), 1),
        "seed": int(rng.integers(0, 2**31 - 1)),
    }
    capacity = get_town({"type": "grid", **town}).vehicle_capacity
    noise: dict[str, Any] = {"enabled": bool(rng.random() < 0.7)}
    if noise["enabled"]:
        noise.update(
            onset_rate=_range(rng, "onset_rate"),
            duration_s=_range(rng, "duration_s"),
            steer_magnitude=_range(rng, "steer_magnitude"),
            pedal_magnitude=_range(rng, "pedal_magnitude"),
            steer_share=round(float(rng.uniform(0.0, 1.0)), 3),
        )
    camera = {
        "type": "front_camera",
        "width": _int(rng, "width"),
        "height": _int(rng, "height"),
        "fov_deg": round(float(rng.uniform(*RANGES["fov_deg"])), 1),
    }
    return {
        "town": town,
        "n_vehicles": _int(rng, "n_vehicles", high=capacity),
        "n_pedestrians": _int(rng, "n_pedestrians"),
        "noise": noise,
        "sensors": {"rgb": camera},
    }


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in deeply (a copy)."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def non_finite(arrays: Mapping[str, Any]) -> dict[str, int]:
    """``{array name: count of NaN/inf values}`` over every floating-point array (zeros left out)."""
    bad = {}
    for name, value in arrays.items():
        array = np.asarray(value)
        if np.issubdtype(array.dtype, np.floating):
            count = int(array.size - np.isfinite(array).sum())
            if count:
                bad[name] = count
    return bad


def fuzz_episode(base: dict[str, Any], index: int, base_seed: int = 0) -> dict[str, Any]:
    """Samples, validates and records episode ``index``; returns what happened (never raises)."""
    from mtlfd.data.generate import record_episode
    from mtlfd.sim.config import SimConfig

    rng = np.random.default_rng([base_seed, index])
    seed = int(rng.integers(0, 2**31 - 1))
    max_frames = _int(rng, "max_frames")
    result: dict[str, Any] = {"index": index, "seed": seed, "max_frames": max_frames}
    stage = "sample"
    start = time.perf_counter()
    try:
        overrides = sample_overrides(rng)
        result["overrides"] = overrides
        stage = "config"
        cfg = _merge(base, overrides)
        SimConfig.from_mapping(cfg)
        stage = "record"
        arrays, _attrs = record_episode(cfg, seed, max_frames, annotators={"primitives": {}})
        result["frames"] = len(arrays["speed"])
        result["non_finite"] = non_finite(arrays)
    except Exception as error:
        result["error"] = {
            "stage": stage,
            "type": type(error).__name__,
            "message": str(error)[:500],
            "traceback": traceback.format_exc()[-2000:],
        }
    result["seconds"] = round(time.perf_counter() - start, 3)
    return result


def run(episodes: int, base_seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Fuzzes ``episodes`` episodes; returns the totals and every failing episode."""
    base = base_sim_cfg()
    start = time.perf_counter()
    results = []
    for index in range(episodes):
        results.append(fuzz_episode(base, index, base_seed))
        if progress and (index + 1) % 10 == 0:
            failed = sum(1 for r in results if "error" in r or r.get("non_finite"))
            print(f"{index + 1}/{episodes} episodes, {failed} failed, {time.perf_counter() - start:.0f} s")
    wall = time.perf_counter() - start
    errors = [r for r in results if "error" in r]
    bad = [r for r in results if r.get("non_finite")]
    frames = [r["frames"] for r in results if "frames" in r]
    return {
        "episodes": episodes,
        "base_seed": base_seed,
        "exceptions": len(errors),
        "non_finite_episodes": len(bad),
        "non_finite_values": sum(sum(r["non_finite"].values()) for r in bad),
        "frames": int(sum(frames)),
        "wall_s": round(wall, 1),
        "s_per_episode": round(wall / max(episodes, 1), 3),
        "ranges": {k: list(v) for k, v in RANGES.items()},
        "failures": errors + bad,
        "machine": f"{platform.machine()}, {platform.python_version()}, 1 torch/OMP thread",
    }


def markdown(summary: Mapping[str, Any]) -> str:
    """The results table (and the failing seeds, if any)."""
    lines = [
        "| episodes | frames | exceptions | episodes with non-finite values | non-finite values "
        "| wall time | s / episode |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        f"| {summary['episodes']} | {summary['frames']} | {summary['exceptions']} "
        f"| {summary['non_finite_episodes']} | {summary['non_finite_values']} | {summary['wall_s']:.0f} s "
        f"| {summary['s_per_episode']:.2f} |",
        "",
        "Sampled: " + ", ".join(f"{k} {v[0]}-{v[1]}" for k, v in summary["ranges"].items())
        + "; DART noise on with p = 0.7; town seed and episode seed random. "
        f"Base seed {summary['base_seed']}; {summary['machine']}.",
    ]  # fmt: skip
    for failure in summary["failures"]:
        what = failure.get("error") or {
            "stage": "check",
            "type": "non-finite",
            "message": failure["non_finite"],
        }
        lines.append(
            f"- episode {failure['index']} (seed {failure['seed']}, overrides "
            f"`{json.dumps(failure.get('overrides'))}`): {what['stage']} {what['type']}: {what['message']}"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: ``--episodes N --seed S --out DIR``; exit 1 when any episode failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0, help="base seed of the sampled configs and episodes")
    parser.add_argument("--out", type=Path, default=HERE / "results")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    summary = run(args.episodes, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sim_fuzz.json").write_text(json.dumps(summary, indent=2))
    table = markdown(summary)
    (args.out / "sim_fuzz.md").write_text(table)
    print(table)
    return 1 if summary["exceptions"] or summary["non_finite_episodes"] else 0


if __name__ == "__main__":
    sys.exit(main())
