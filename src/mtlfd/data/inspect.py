"""Pictures of a dataset: a strip of frames with their labels, and label histograms (matplotlib).

Used by ``mtlfd-dataset show PATH --out DIR`` and for the figures in ``docs/dataset.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mtlfd.data.store import DemoStore
from mtlfd.names import AFFORDANCES, COMMANDS, CONTROLS, PRIMITIVES


def _pick_frames(primitives: np.ndarray, count: int, rng: np.random.Generator) -> list[int]:
    """One frame per primitive where it occurs (so the strip shows each), topped up at random."""
    picked: list[int] = []
    for i in range(primitives.shape[1]):
        hits = np.flatnonzero(primitives[:, i])
        if len(hits) and len(picked) < count:
            picked.append(int(rng.choice(hits)))
    rest = np.setdiff1d(np.arange(len(primitives)), picked)
    extra = rng.choice(rest, size=min(count - len(picked), len(rest)), replace=False)
    return sorted(set(picked) | {int(x) for x in extra})


def _caption(arrays: dict[str, np.ndarray], t: int) -> str:
    aff, mask = arrays["affordances"][t], arrays["affordance_mask"][t]
    lead = f"{aff[0]:.0f} m @ {aff[1]:.1f} m/s" if mask[0] else "none"
    on = [p for p, v in zip(PRIMITIVES, arrays["primitives"][t], strict=True) if v]
    steer, throttle, brake = arrays["controls"][t]
    return "\n".join(
        [
            f"{COMMANDS[int(arrays['command'][t])]}  {arrays['speed'][t]:.1f} m/s"
            + ("  NOISE" if arrays["noise"][t] else ""),
            f"steer {steer:+.2f} thr {throttle:.2f} brk {brake:.2f}",
            f"lead {lead}  opp {aff[4]:.0%}",
            ", ".join(on),
        ]
    )


def picture_strip(store: DemoStore, out: Path, count: int = 8, seed: int = 0) -> Path:
    """Writes ``out/strip.png``: ``count`` frames (one per primitive first) with their labels below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["rgb", "speed", "command", "controls", "noise", "affordances", "affordance_mask", "primitives"]
    arrays, _ = store.load(keys)
    frames = _pick_frames(arrays["primitives"], count, np.random.default_rng(seed))
    cols = min(4, len(frames))
    rows = -(-len(frames) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, t in zip(axes.ravel(), frames, strict=False):
        ax.imshow(arrays["rgb"][t])
        ax.set_title(f"frame {t}", fontsize=8)
        ax.text(
            0.0, -0.04, _caption(arrays, t), transform=ax.transAxes, va="top", fontsize=7, family="monospace"
        )
    fig.tight_layout()
    path = Path(out) / "strip.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def label_histograms(store: DemoStore, out: Path) -> Path:
    """Writes ``out/histograms.png``: each affordance (valid entries only), controls, primitive rates."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arrays, _ = store.load(["affordances", "affordance_mask", "controls", "primitives", "speed"])
    panels = len(AFFORDANCES) + len(CONTROLS) + 2
    cols = 6
    fig, axes = plt.subplots(-(-panels // cols), cols, figsize=(3.0 * cols, 2.3 * -(-panels // cols)))
    axes = axes.ravel()
    for i, name in enumerate(AFFORDANCES):
        valid = arrays["affordance_mask"][:, i]
        axes[i].hist(arrays["affordances"][valid, i], bins=30, color="tab:blue")
        axes[i].set_title(f"{name}\n(present {valid.mean():.0%})", fontsize=8)
    for j, name in enumerate(CONTROLS):
        axes[len(AFFORDANCES) + j].hist(arrays["controls"][:, j], bins=30, color="tab:orange")
        axes[len(AFFORDANCES) + j].set_title(f"clean {name}", fontsize=8)
    speed_ax, prim_ax = axes[panels - 2], axes[panels - 1]
    speed_ax.hist(arrays["speed"], bins=30, color="tab:green")
    speed_ax.set_title("speed (m/s)", fontsize=8)
    prim_ax.barh(PRIMITIVES, arrays["primitives"].mean(axis=0), color="tab:purple")
    prim_ax.set_title("primitive frequency", fontsize=8)
    prim_ax.tick_params(labelsize=7)
    for ax in axes[panels:]:
        ax.axis("off")
    fig.tight_layout()
    path = Path(out) / "histograms.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
