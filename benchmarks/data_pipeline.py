"""Data pipeline benchmark: bytes/frame on disk, write frames/s, windows/s served, vs model samples/s.

    .venv/bin/python benchmarks/data_pipeline.py                      # generate 4 episodes (sim default)
    .venv/bin/python benchmarks/data_pipeline.py --path data/demos     # an existing dataset
    .venv/bin/python benchmarks/data_pipeline.py --sim tiny --episodes 8 --kills 10

Everything runs with ``torch.set_num_threads(1)`` (one core). Results go to
``benchmarks/results/data_pipeline.{json,md}``; the figures in ``docs/dataset.md`` are these.
Measured:

* **bytes/frame**: the dataset folder's size over its frame count, and the rgb array's compression
  ratio against raw uint8;
* **write frames/s**: :func:`mtlfd.data.store.write_episode` alone (compression + files), re-writing
  the dataset's episodes into a temp folder;
* **windows/s**: batches from ``DemoDataModule.train_dataloader()`` passed through
  ``on_after_batch_transfer`` in training mode (uint8 -> float + the paper's augmentation set),
  with frames in memory and, for comparison, read from zarr per window;
* **model samples/s**: one Adam training step of the MT-LfD network (small CNN and ResNet-50 at the
  dataset's resolution) on the same batches — what the data side has to keep up with;
* **kill/resume** (``--kills N``): SIGKILL the generator N times at random moments, rerun, and check
  the dataset ends complete with no partial episode.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import harness
import numpy as np
import torch
from omegaconf import OmegaConf

from mtlfd.data import store
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.schema import ARRAYS
from mtlfd.paths import config_dir


def compose(config: str, overrides: list[str]) -> Any:
    """A composed Hydra config from ``conf/`` (plugins and built-ins loaded first)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return hydra_compose(config_name=config, overrides=overrides)


def folder_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def disk_figures(root: Path) -> dict[str, float]:
    demos = store.DemoStore(root)
    frames = sum(demos.lengths().values())
    height, width = demos.image_shape()
    rgb = sum(folder_bytes(folder / "rgb") for folder in demos.episodes.values())
    total = folder_bytes(root / store.EPISODES)
    return {
        "frames": frames,
        "image": f"{height}x{width}",
        "bytes_per_frame": total / frames,
        "rgb_bytes_per_frame": rgb / frames,
        "rgb_compression_ratio": height * width * 3 / (rgb / frames),
    }


def write_speed(root: Path) -> float:
    """Frames/s of the episode writer alone (episodes read back, written again into a temp folder)."""
    demos = store.DemoStore(root)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "copy"
        store.create_store(out, {"sim": {}, "base_seed": 0, "annotators": None, "max_frames": None})
        seconds, frames = 0.0, 0
        for index in demos.episodes:
            arrays = {key: demos.read(index, key) for key in ARRAYS}
            start = time.perf_counter()
            store.write_episode(out, index, arrays, {"seed": index})
            seconds += time.perf_counter() - start
            frames += len(arrays["speed"])
    return frames / seconds


class _Training:
    training = True


def windows_per_second(root: Path, batch_size: int, augment: Any, memory_gb: float, seconds: float) -> float:
    """Windows/s through the training loader and the on-device batch step (augmentation included)."""
    dm = DemoDataModule(
        str(root), batch_size=batch_size, val_fraction=0.0, augment=augment, memory_budget_gb=memory_gb
    )
    dm.setup()
    dm.trainer = _Training()
    served, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for batch in dm.train_dataloader():
            served += len(dm.on_after_batch_transfer(batch, 0)["frames"])
            if time.perf_counter() - start >= seconds:
                break
    return served / (time.perf_counter() - start)


def model_samples_per_second(root: Path, encoder: str, batch_size: int, steps: int) -> float | None:
    """Samples/s of an Adam training step of the MT-LfD network on real batches (None if unavailable)."""
    try:
        from mtlfd.models.mtlfd import build_network
        from mtlfd.plugins import load_builtins

        load_builtins("models")
        cfg = compose("train", [f"encoder={encoder}"])
    except Exception as err:  # the models part may be absent in a partial checkout
        print(f"model benchmark skipped ({encoder}): {err}")
        return None
    net = build_network(OmegaConf.to_container(cfg.model, resolve=True))
    optim = torch.optim.Adam(net.parameters(), lr=3e-4)
    dm = DemoDataModule(str(root), batch_size=batch_size, val_fraction=0.0, augment=None)
    dm.setup()
    batches = [
        dm.on_after_batch_transfer(b, 0)
        for b, _ in zip(dm.train_dataloader(), range(steps + 1), strict=False)
    ]

    def step(batch: dict) -> None:
        out = net(batch["frames"], batch["speed"], batch["command"])
        loss = torch.nn.functional.mse_loss(out["controls"], batch["controls"])
        loss = loss + torch.nn.functional.binary_cross_entropy_with_logits(
            out["primitive_logits"], batch["primitives"]
        )
        optim.zero_grad()
        loss.backward()
        optim.step()

    step(batches[0])  # warm-up
    start = time.perf_counter()
    for batch in batches[1:]:
        step(batch)
    return batch_size * (len(batches) - 1) / (time.perf_counter() - start)


def generate_dataset(root: Path, sim: list[str], episodes: int, max_frames: int) -> float:
    """Generates ``episodes`` real episodes with ``mtlfd-generate``; returns generation frames/s."""
    start = time.perf_counter()
    subprocess.run(_generate_cmd(root, sim, episodes, max_frames), check=True)
    return sum(store.DemoStore(root).lengths().values()) / (time.perf_counter() - start)


def _generate_cmd(root: Path, sim: list[str], episodes: int, max_frames: int) -> list[str]:
    """``mtlfd-generate`` for ``root``; ``sim`` = Hydra overrides choosing the simulator config."""
    return [
        sys.executable, "-m", "mtlfd.cli.generate", f"path={root}", *sim, f"episodes={episodes}",
        "frames=null", f"max_frames={max_frames}", "progress=false", f"hydra.run.dir={root.parent / 'hydra'}",
    ]  # fmt: skip


def kill_resume(
    root: Path, sim: list[str], episodes: int, max_frames: int, kills: int, seed: int = 0
) -> dict:
    """SIGKILLs the generator ``kills`` times at random moments, then lets it finish; checks the result."""
    rng = random.Random(seed)
    cmd = _generate_cmd(root, sim, episodes, max_frames)
    done_kills, mid_write = 0, 0
    while done_kills < kills:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(1.0, 8.0))
        if proc.poll() is not None:
            break
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done_kills += 1
        partial = root / store.PARTIAL
        mid_write += partial.is_dir() and any(partial.iterdir())
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    demos = store.DemoStore(root)
    for index in demos.episodes:
        for key in ARRAYS:
            demos.read(index, key)
    partial = list((root / store.PARTIAL).iterdir())
    return {
        "kills": done_kills,
        "kills_mid_write": mid_write,
        "episodes": len(demos.episodes),
        "target": episodes,
        "partials_left": len(partial),
    }


def markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Data pipeline benchmark",
        "",
        f"`{results['command']}` on {results['machine']}.",
        "",
    ]
    lines += harness.table(
        ("measure", "value"),
        [(key, f"{v:,.1f}" if isinstance(v, float) else v) for key, v in results["figures"].items()],
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--path", type=Path, help="existing dataset (default: generate one in a temp folder)")
    parser.add_argument("--sim", default="default", help="conf/sim option used when generating")
    parser.add_argument("--override", action="append", default=[], help="extra Hydra override for generation")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--max-frames", type=int, default=150)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=5.0, help="duration of each windows/s measurement")
    parser.add_argument("--model-steps", type=int, default=3, help="0 skips the model measurement")
    parser.add_argument("--kills", type=int, default=0, help="SIGKILL/resume rounds (0 = skip)")
    args = parser.parse_args()
    harness.set_threads(args.threads)
    sim = [f"sim={args.sim}", *args.override]
    tmp = Path(tempfile.mkdtemp(prefix="mtlfd_bench_"))
    figures: dict[str, Any] = {}
    try:
        root = args.path
        if root is None:
            root = tmp / "demos"
            figures["generate frames/s (simulator + labels + write, 1 process)"] = generate_dataset(
                root, sim, args.episodes, args.max_frames
            )
        disk = disk_figures(root)
        figures.update({f"dataset {k}": v for k, v in disk.items()})
        figures["write frames/s (writer only)"] = write_speed(root)
        augment = OmegaConf.to_container(OmegaConf.load(config_dir() / "data" / "default.yaml").augment)
        figures["windows/s, in memory, no augmentation"] = windows_per_second(
            root, args.batch_size, None, 8.0, args.seconds
        )
        figures["windows/s, in memory, paper augmentation"] = windows_per_second(
            root, args.batch_size, augment, 8.0, args.seconds
        )
        figures["windows/s, zarr per window, paper augmentation"] = windows_per_second(
            root, args.batch_size, augment, 0.0, args.seconds
        )
        for encoder in ("small_cnn", "resnet50") if args.model_steps else ():
            value = model_samples_per_second(root, encoder, args.batch_size, args.model_steps)
            if value is not None:
                figures[f"model training samples/s, {encoder}"] = value
        if args.kills:
            figures["kill/resume"] = kill_resume(
                tmp / "killed", sim, args.episodes, args.max_frames, args.kills
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    import platform

    results = {
        "command": " ".join(["python", *sys.argv]),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {torch.get_num_threads()} torch thread, "
        f"load average {os.getloadavg()[0]:.1f} at the end (other jobs share the cores)",
        "figures": figures,
    }
    harness.write(args.out, "data_pipeline", results, markdown(results))


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
