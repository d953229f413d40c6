"""Seeded expert episodes -> the simulator's must-show figures (issue 3), as JSON + a markdown table.

    .venv/bin/python experiments/sim_stats/sim_stats.py --episodes 100    # default town, no cameras (~15 min)
    .venv/bin/python experiments/sim_stats/sim_stats.py --episodes 5 --sim tiny    # a smoke run
    .venv/bin/python experiments/sim_stats/sim_stats.py --episodes 100 --lanes 2 \\
        --out experiments/sim_stats/results/sim_stats_2lanes
    .venv/bin/python experiments/sim_stats/sim_stats.py --episodes 1 --figures docs/img  # + the docs pictures
    # shards: --first-seed 1000 --episodes 50 --out a; --first-seed 1050 ... --out b;
    # then --merge a.json b.json

Per episode it records how it ended, and per frame the ego's and the NPCs' state. Reported:
success (goal reached) and collision rates; NPC mean speed / speed limit, fraction of NPCs stopped
and the longest any NPC stood still (a junction deadlock shows as a long wait); the ego's stopped
frames split by cause (at a stop line it was not admitted past = red light / right of way, behind a
vehicle, for a pedestrian); overtakes through the opposite lane; and what the noise did: share of
frames with noise on, mean |executed - clean| with noise on and off (the labels stay clean).

Label figures (issue 10): the share of stop frames (< 0.5 m/s) by visible cause and without one
(``mtlfd.sim.affordances.stop_reason``); the ego's red-light entries (it enters a junction connector
whose movement has been red for a whole frame); frames with > 10 % of the footprint on the sidewalk
while noise acts or within ``NOISE_SETTLE_S`` after it vs noise-free ones; pedestrian affordances
that lie outside the camera's field of view; and, from the primitive annotator run on each
episode, the share of frames each primitive is on and of turn frames with no junction nearby.
"""

from __future__ import annotations

import argparse
import json
import os
from collections import Counter
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from omegaconf import OmegaConf

from mtlfd.data.annotators import build_annotators
from mtlfd.names import AFFORDANCES, PRIMITIVES
from mtlfd.paths import REPO_ROOT
from mtlfd.sim.affordances import STOP_REASONS, stop_reason
from mtlfd.sim.rollout import Demonstrator
from mtlfd.sim.state import RED
from mtlfd.sim.traffic import FAR_M

RESULTS = Path(__file__).resolve().parent / "results"
_SIDEWALK = AFFORDANCES.index("sidewalk_fraction")
#: A frame is "noise-free" when no noise acted in the last this many seconds (its swerve has settled).
NOISE_SETTLE_S = 3.0
#: Frames within this many seconds of a junction frame count as "at a junction" for the turn check.
JUNCTION_NEAR_S = 1.5


def load_sim_config(name: str) -> dict:
    """``conf/sim/<name>.yaml`` with its defaults list resolved (one level, as Hydra would)."""
    path = REPO_ROOT / "conf" / "sim" / f"{name}.yaml"
    cfg = OmegaConf.load(path)
    base = OmegaConf.create()
    for entry in cfg.pop("defaults", []):
        if entry != "_self_":
            base = OmegaConf.merge(base, OmegaConf.load(path.parent / f"{entry}.yaml"))
    return OmegaConf.to_container(OmegaConf.merge(base, cfg), resolve=True)


def stop_cause(demo: Demonstrator) -> str:
    """Why the ego stands still: "junction" (not admitted at its line), "vehicle", "pedestrian", "other"."""
    world, t = demo.world, demo.world.traffic
    at_line = not world.town.is_connector[world.lane] and not t.admitted[0] and t.leader[0] < 0
    if at_line and world.town.length[world.lane] - world.lane_s < 12.0 and t.gap[0] < FAR_M:
        return "junction"
    if t.leader[0] >= 1:
        return "vehicle"
    if demo.expert._pedestrian_gap(world) < 10.0:
        return "pedestrian"
    return "other"


def ped_outside_view(record, half_fov: float, mount_forward: float = 0.5) -> tuple[int, int]:
    """(valid pedestrian affordances, of them outside the camera's field of view) in one frame."""
    valid = outside = 0
    for kind in ("approaching", "departing"):
        i = AFFORDANCES.index(f"ped_{kind}_lon")
        if record.affordance_mask[i]:
            lon, lat = float(record.affordances[i]), float(record.affordances[i + 1])
            valid += 1
            outside += int(abs(np.arctan2(lat, lon - mount_forward)) > half_fov)
    return valid, outside


def run_episode(cfg: dict, seed: int) -> dict:
    """One episode's figures."""
    demo = Demonstrator(cfg, seed)
    annotator = build_annotators(None)["primitives"]
    half_fov = np.radians(demo.cfg.sensors["rgb"].get("fov_deg", 100.0)) / 2
    stops: Counter = Counter()
    reasons: Counter = Counter()
    frames = noisy = 0
    npc_speed, npc_stopped, diff_on, diff_off = [], [], [], []
    label_inputs: dict[str, list] = {k: [] for k in annotator.inputs}
    max_wait = 0.0
    ped_valid = ped_outside = red_entries = 0
    sidewalk = {"noisy": 0, "noise_free": 0, "noise_free_frames": 0}
    since_noise = np.inf
    world = demo.world
    lane, lights = None, None
    for record in demo:
        frames += 1
        world = demo.world
        stats = world.npc_stats()
        npc_speed.append(stats["speed_ratio"])
        npc_stopped.append(stats["stopped"])
        max_wait = max(max_wait, stats["max_wait_s"])
        if record.speed < 0.1:
            stops[stop_cause(demo)] += 1
        reasons[STOP_REASONS[stop_reason(world)]] += 1
        if lane is not None and world.lane != lane and world.in_junction and world.lights[world.lane] == RED:
            red_entries += int(lights[world.lane] == RED)  # red for a whole frame: not the yellow edge
        lane, lights = world.lane, world.lights.copy()
        diff = float(np.abs(record.executed - record.controls).sum())
        (diff_on if record.noise else diff_off).append(diff)
        noisy += record.noise
        since_noise = 0.0 if record.noise else since_noise + 1.0 / demo.cfg.record_hz
        on_sidewalk = record.affordances[_SIDEWALK] > 0.1
        if since_noise >= NOISE_SETTLE_S:
            sidewalk["noise_free_frames"] += 1
            sidewalk["noise_free"] += int(on_sidewalk)
        else:
            sidewalk["noisy"] += int(on_sidewalk)
        valid, outside = ped_outside_view(record, half_fov)
        ped_valid, ped_outside = ped_valid + valid, ped_outside + outside
        for key in annotator.inputs:
            label_inputs[key].append(np.asarray(getattr(record, key)))
    labels = label_figures({k: np.stack(v) for k, v in label_inputs.items()}, annotator, demo.cfg.record_hz)
    return {
        "seed": seed,
        "done_reason": record.done_reason,
        "frames": frames,
        "route_m": world.route.length_m,
        "completion": world.route_completion,
        "overtakes": demo.expert.overtakes,
        "lane_changes": demo.expert.lane_changes,
        "side_passes": demo.expert.side_passes,
        "npc_lane_changes": world.traffic.lane_changes,
        "npcs": world.traffic.n,
        "record_hz": demo.cfg.record_hz,
        "stopped": {k: v / frames for k, v in stops.items()},
        "stop_reasons": dict(reasons),
        "red_light_entries": red_entries,
        "sidewalk_frames": {k: int(v) for k, v in sidewalk.items()},
        "ped_affordances": {"valid": ped_valid, "outside_view": ped_outside},
        "labels": labels,
        "npc_speed_ratio": float(np.mean(npc_speed)),
        "npc_stopped": float(np.mean(npc_stopped)),
        "npc_max_wait_s": max_wait,
        "noise_share": noisy / frames,
        "noise_diff_on": float(np.mean(diff_on)) if diff_on else 0.0,
        "noise_diff_off": float(np.mean(diff_off)) if diff_off else 0.0,
    }


def label_figures(arrays: dict[str, np.ndarray], annotator, fps: float) -> dict:
    """Frames with each primitive on, and turn frames with no junction within ``JUNCTION_NEAR_S``."""
    prims = annotator(arrays, fps)
    near = round(JUNCTION_NEAR_S * fps) + 2
    junction = np.convolve(np.asarray(arrays["in_junction"], float), np.ones(2 * near + 1), "same") > 0
    turns = prims[:, PRIMITIVES.index("turn_left")] | prims[:, PRIMITIVES.index("turn_right")]
    return {
        "positive": {name: int(prims[:, i].sum()) for i, name in enumerate(PRIMITIVES)},
        "turn_off_junction": int((turns & ~junction).sum()),
    }


def summarise(episodes: list[dict]) -> dict:
    """Rates and means over episodes."""
    n = len(episodes)
    reasons = Counter(e["done_reason"] for e in episodes)
    frames = np.array([e["frames"] for e in episodes], float)

    def weighted(key: str) -> float:
        return float(np.average([e[key] for e in episodes], weights=frames))

    stopped = {
        c: float(np.average([e["stopped"].get(c, 0.0) for e in episodes], weights=frames))
        for c in ("junction", "vehicle", "pedestrian", "other")
    }
    return {
        "episodes": n,
        "success": reasons["goal"] / n,
        "collision": reasons["collision"] / n,
        "done_reasons": dict(reasons),
        "mean_completion": float(np.mean([e["completion"] for e in episodes])),
        "npc_speed_ratio": weighted("npc_speed_ratio"),
        "npc_stopped": weighted("npc_stopped"),
        "npc_max_wait_s": float(max(e["npc_max_wait_s"] for e in episodes)),
        "ego_stopped": stopped,
        "ego_stopped_not_junction_or_pedestrian": stopped["vehicle"] + stopped["other"],
        "overtakes": int(sum(e["overtakes"] for e in episodes)),
        "episodes_with_overtake": sum(e["overtakes"] > 0 for e in episodes) / n,
        **lane_change_rates(episodes),
        "noise_share": weighted("noise_share"),
        "noise_diff_on": weighted("noise_diff_on"),
        "noise_diff_off": weighted("noise_diff_off"),
        **label_summary(episodes),
    }


def lane_change_rates(episodes: list[dict]) -> dict:
    """The ego's lane changes along the road per km it drove (and how many of them began a pass in its
    own direction), and the NPCs' per NPC-minute (multi-lane towns; 0 where every road has one lane
    per direction). Episodes recorded before lane changes or side passes existed count as none."""
    km = sum(e["completion"] * e["route_m"] for e in episodes) / 1000.0
    npc_minutes = sum(e.get("npcs", 0) * e["frames"] / e.get("record_hz", 1.0) for e in episodes) / 60.0
    ego = sum(e.get("lane_changes", 0) for e in episodes)
    npc = sum(e.get("npc_lane_changes", 0) for e in episodes)
    return {
        "side_passes": int(sum(e.get("side_passes", 0) for e in episodes)),
        "lane_changes": int(ego),
        "lane_changes_per_km": ego / km if km else 0.0,
        "npc_lane_changes_per_npc_minute": npc / npc_minutes if npc_minutes else 0.0,
    }


def label_summary(episodes: list[dict]) -> dict:
    """Stop causes, red-light entries, sidewalk frames and label shares over all frames of all episodes."""
    frames = sum(e["frames"] for e in episodes)
    reasons = Counter()
    positive = Counter()
    for e in episodes:
        reasons.update(e["stop_reasons"])
        positive.update(e["labels"]["positive"])
    stop_frames = sum(v for k, v in reasons.items() if k != "moving")
    turns = positive["turn_left"] + positive["turn_right"]
    ped = {k: sum(e["ped_affordances"][k] for e in episodes) for k in ("valid", "outside_view")}
    side = {
        k: sum(e["sidewalk_frames"][k] for e in episodes)
        for k in ("noisy", "noise_free", "noise_free_frames")
    }
    return {
        "stop_frames": stop_frames / frames,
        "stop_reasons": {k: reasons[k] / max(stop_frames, 1) for k in STOP_REASONS[1:]},
        "red_light_entries": int(sum(e["red_light_entries"] for e in episodes)),
        "sidewalk_noisy": side["noisy"] / frames,
        "sidewalk_noise_free": side["noise_free"] / max(side["noise_free_frames"], 1),
        "ped_outside_view": ped["outside_view"] / max(ped["valid"], 1),
        "primitive_share": {name: positive[name] / frames for name in PRIMITIVES},
        "turn_off_junction": sum(e["labels"]["turn_off_junction"] for e in episodes) / max(turns, 1),
    }


def markdown(s: dict) -> str:
    rows = [
        ("episodes", f"{s['episodes']}"),
        ("success (goal reached)", f"{100 * s['success']:.0f} %"),
        ("collision", f"{100 * s['collision']:.0f} %"),
        ("end reasons", ", ".join(f"{k or 'none'}: {v}" for k, v in sorted(s["done_reasons"].items()))),
        ("NPC mean speed / limit", f"{s['npc_speed_ratio']:.2f}"),
        ("NPCs stopped (share of NPC-frames)", f"{100 * s['npc_stopped']:.0f} %"),
        ("longest NPC standstill", f"{s['npc_max_wait_s']:.0f} s"),
        (
            "ego stopped at a stop line (red / right of way)",
            f"{100 * s['ego_stopped']['junction']:.0f} % of frames",
        ),
        ("ego stopped for a pedestrian", f"{100 * s['ego_stopped']['pedestrian']:.0f} % of frames"),
        (
            "ego stopped otherwise (queues, other)",
            f"{100 * s['ego_stopped_not_junction_or_pedestrian']:.0f} % of frames",
        ),
        (
            "overtakes through the opposite lane",
            f"{s['overtakes']} ({100 * s['episodes_with_overtake']:.0f} % of episodes)",
        ),
        (
            "lane changes along the road (ego; NPCs)",
            f"{s.get('lane_changes', 0)} = {s.get('lane_changes_per_km', 0.0):.2f} per km driven; "
            f"{s.get('npc_lane_changes_per_npc_minute', 0.0):.2f} per NPC-minute",
        ),
        ("passes through a side lane in its own direction (ego)", str(s.get("side_passes", 0))),
        ("frames with noise on", f"{100 * s['noise_share']:.0f} %"),
        (
            "mean abs(executed - clean), noise on / off",
            f"{s['noise_diff_on']:.3f} / {s['noise_diff_off']:.3f}",
        ),
        ("ego stopped (< 0.5 m/s)", f"{100 * s['stop_frames']:.0f} % of frames"),
        (
            "stop frames by cause",
            ", ".join(f"{k}: {100 * v:.1f} %" for k, v in s["stop_reasons"].items()),
        ),
        ("stop frames without a visible cause", f"{100 * s['stop_reasons']['unseen']:.1f} %"),
        ("red-light entries (ego)", f"{s['red_light_entries']}"),
        (
            "footprint > 10 % on the sidewalk: noise acting / noise-free frames",
            f"{100 * s['sidewalk_noisy']:.2f} % of all frames / "
            f"{100 * s['sidewalk_noise_free']:.2f} % of noise-free frames",
        ),
        ("pedestrian affordances outside the camera's view", f"{100 * s['ped_outside_view']:.0f} %"),
        (
            "primitives positive (share of frames)",
            ", ".join(f"{k}: {100 * v:.1f} %" for k, v in s["primitive_share"].items()),
        ),
        (
            "turn_* frames with no junction within 1.5 s",
            f"{100 * s['turn_off_junction']:.1f} % of turn frames",
        ),
    ]
    return "| figure | value |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows) + "\n"


def draw_figures(cfg: dict, out_dir: Path, seed: int = 1000) -> list[Path]:
    """Writes the town map (with the episode's route) and a strip of front-camera / bird's-eye frames."""
    import cv2

    from mtlfd.sim.config import get_raster
    from mtlfd.sim.sensors import coloured_raster

    out_dir.mkdir(parents=True, exist_ok=True)
    demo = Demonstrator({**cfg, "render": True}, seed, max_frames=6 * 40)
    records = list(demo)
    raster = get_raster(demo.cfg.town)
    town_map = coloured_raster(raster).copy()
    route, _ = demo.world.route.pose(np.arange(0.0, demo.world.route.goal_s, 2.0))
    px = raster.world_to_pixel(route).astype(np.int32)
    cv2.polylines(town_map, [px.reshape(-1, 1, 2)], False, (230, 40, 40), max(2, town_map.shape[0] // 300))
    scale = 1000 / max(town_map.shape[:2])
    town_map = cv2.resize(town_map, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    picks = records[:: max(1, len(records) // 4)][:4]
    strip = np.concatenate([r.rgb for r in picks], axis=1)
    width = strip.shape[1] // len(picks)
    bevs = np.concatenate(
        [cv2.resize(r.bev, (width, width), interpolation=cv2.INTER_NEAREST) for r in picks], axis=1
    )
    paths = [out_dir / "sim_town_map.png", out_dir / "sim_frames.png"]
    cv2.imwrite(str(paths[0]), cv2.cvtColor(town_map, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(paths[1]), cv2.cvtColor(np.concatenate([strip, bevs]), cv2.COLOR_RGB2BGR))
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--sim", default="default", help="conf/sim/<name>.yaml")
    parser.add_argument("--first-seed", type=int, default=1000, help="seeds first..first+episodes-1")
    parser.add_argument("--lanes", type=int, default=None, help="lanes per direction (town.lanes)")
    parser.add_argument("--out", type=Path, default=RESULTS / "sim_stats")
    parser.add_argument(
        "--figures", type=Path, default=None, help="also draw the docs figures into this folder"
    )
    parser.add_argument(
        "--merge", type=Path, nargs="+", help="merge the episodes of earlier runs (shards) instead"
    )
    args = parser.parse_args()
    if args.merge:
        episodes = [e for path in args.merge for e in json.loads(path.read_text())["episodes"]]
        write(args.out, episodes)
        return
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    cfg = {**load_sim_config(args.sim), "render": False}
    if args.lanes is not None:
        cfg["town"] = {**cfg["town"], "lanes": args.lanes}
    if args.figures:
        print("wrote", *draw_figures(cfg, args.figures, args.first_seed))
    episodes = []
    for seed in range(args.first_seed, args.first_seed + args.episodes):
        episodes.append(run_episode(cfg, seed))
        e = episodes[-1]
        print(
            f"seed {seed}: {e['done_reason']} after {e['frames']} frames, overtakes {e['overtakes']}, "
            f"lane changes {e['lane_changes']}",
            flush=True,
        )
        write(
            args.out, episodes, quiet=True
        )  # a checkpoint after every episode: long runs can be merged early
    write(args.out, episodes)


def write(out: Path, episodes: list[dict], quiet: bool = False) -> None:
    """Writes ``out``.json (summary + episodes) and ``out``.md (the summary table)."""
    summary = summarise(episodes)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"summary": summary, "episodes": episodes}, indent=2))
    out.with_suffix(".md").write_text(markdown(summary))
    if not quiet:
        print(markdown(summary))


if __name__ == "__main__":
    main()
