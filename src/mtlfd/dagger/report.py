"""The per-iteration table and plot of a DAgger run: ``iterations.csv`` / ``.md`` / ``.png``.

The table puts every iteration's closed-loop success next to the expert's, so all of them must be
scored on one benchmark version (a run resumed across a version change is refused, not mixed).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mtlfd.eval.metrics import wilson_interval
from mtlfd.eval.suites import require_one_version, results_version

#: Columns of ``iterations.csv``, in order.
COLUMNS: tuple[str, ...] = (
    "iteration", "beta", "episodes_added", "frames_added", "frames_total", "policy_fraction", "takeovers",
    "steps", "val_control_mse", "selection_successes", "selection_episodes", "successes", "episodes",
    "success", "success_lo", "success_hi", "route_completion", "driving_score", "shipped",
    "benchmark_version",
)  # fmt: skip


def _with_interval(row: Mapping[str, Any]) -> dict[str, Any]:
    lo, hi = wilson_interval(int(row.get("successes", 0)), int(row.get("episodes", 0)))
    return {**row, "success_lo": lo, "success_hi": hi}


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.4f}" if abs(value) < 0.1 and value != 0 else f"{value:.3f}"
    return str(value)


def benchmark_version(
    rows: Sequence[Mapping[str, Any]], expert: Mapping[str, Any] | None = None
) -> int | None:
    """The one benchmark version of the scored iterations (``benchmark_version`` of a row that has
    episodes; a row without the field was scored on version 1) and the expert's result; None when
    nothing is scored.

    Raises:
        ValueError: when they were scored on different versions.
    """
    versions = {f"iteration {r['iteration']}": results_version(r) for r in rows if r.get("episodes")}
    if expert is not None:
        versions["the expert"] = results_version(expert)
    return require_one_version(versions) if versions else None


def markdown(rows: Sequence[Mapping[str, Any]], expert: Mapping[str, Any] | None = None) -> str:
    """The table as markdown, success with its Wilson 95% interval, then the shipped iteration, the
    expert's line and the benchmark version. The shipped iteration's number is bold; ``selection`` is
    its pooled score on the selection suites (``dagger.select``).

    Raises:
        ValueError: for scores of different benchmark versions (:func:`benchmark_version`).
    """
    version = benchmark_version(rows, expert)
    head = ["iter", "beta", "episodes +", "frames +", "frames", "policy share", "takeovers", "steps",
            "val control MSE", "selection", "success", "route completion", "driving score"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for raw in rows:
        r = _with_interval(raw)
        success = (
            f"{r['successes']}/{r['episodes']} = {r['success']:.2f} "
            f"[{r['success_lo']:.2f}, {r['success_hi']:.2f}]"
            if r.get("episodes")
            else "–"
        )
        chosen = (
            f"{r['selection_successes']}/{r['selection_episodes']}" if r.get("selection_episodes") else "–"
        )
        iteration = f"**{r['iteration']}**" if r.get("shipped") else r["iteration"]
        cells = [iteration, f"{float(r['beta']):g}", r["episodes_added"], r["frames_added"],
                 r["frames_total"], r["policy_fraction"], r["takeovers"], r["steps"], r["val_control_mse"],
                 chosen, success, r["route_completion"], r["driving_score"]]  # fmt: skip
        lines.append("| " + " | ".join(_fmt(c) for c in cells) + " |")
    text = "\n".join(lines) + "\n"
    shipped = [r["iteration"] for r in rows if r.get("shipped")]
    if shipped:
        text += f"\nShipped as `policy.ckpt`: iteration {shipped[0]} (`selected.json` says why).\n"
    if expert is not None:
        wins, n = expert_counts(expert)
        text += f"\nThe expert on the same episodes: {wins}/{n} successes.\n"
    if version is not None:
        text += f"\nClosed-loop scores: benchmark v{version}.\n"
    return text


def expert_counts(results: Mapping[str, Any]) -> tuple[int, int]:
    """``(successes, episodes)`` of a closed-loop result."""
    episodes = results["episodes"]
    return sum(int(bool(e["success"])) for e in episodes), len(episodes)


def plot(rows: Sequence[Mapping[str, Any]], path: Path, expert: Mapping[str, Any] | None = None) -> Path:
    """Four panels over iterations: frames added, val control MSE, success (Wilson band), route completion."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [_with_interval(r) for r in rows]
    ks = [r["iteration"] for r in rows]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.2))
    axes[0].bar(ks, [r["frames_added"] for r in rows], color="tab:gray")
    axes[0].set_title("frames added")
    axes[1].plot(ks, [_nan(r["val_control_mse"]) for r in rows], "o-")
    axes[1].set_title("val control MSE (fixed demo val set)")
    success = [_nan(r["success"]) for r in rows]
    axes[2].plot(ks, success, "o-", label="policy")
    picked = [_ratio(r.get("selection_successes"), r.get("selection_episodes")) for r in rows]
    if any(not math.isnan(v) for v in picked):
        axes[2].plot(ks, picked, "s--", color="tab:green", label="selection suites")
    axes[2].fill_between(ks, [r["success_lo"] for r in rows], [r["success_hi"] for r in rows], alpha=0.2)
    if expert is not None:
        wins, n = expert_counts(expert)
        axes[2].axhline(wins / max(n, 1), color="k", ls="--", label="expert")
    axes[2].legend(loc="lower right")
    axes[2].set_ylim(-0.02, 1.02)
    axes[2].set_title("closed-loop success (95% Wilson)")
    axes[3].plot(ks, [_nan(r["route_completion"]) for r in rows], "o-")
    axes[3].set_ylim(-0.02, 1.02)
    axes[3].set_title("route completion")
    for ax in axes:
        ax.set_xlabel("DAgger iteration")
        ax.set_xticks(ks)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _nan(value: Any) -> float:
    return math.nan if value is None else float(value)


def _ratio(successes: Any, episodes: Any) -> float:
    """``successes / episodes``, NaN when there are none (an iteration not scored)."""
    return float(successes) / float(episodes) if episodes else math.nan


def write_table(
    rows: Sequence[Mapping[str, Any]], run: str | Path, expert: Mapping[str, Any] | None = None
) -> dict[str, Path]:
    """Writes ``iterations.csv``, ``iterations.md`` and ``iterations.png`` into the run folder.

    Raises:
        ValueError: (before writing anything) for scores of different benchmark versions.
    """
    benchmark_version(rows, expert)
    run = Path(run)
    paths = {"csv": run / "iterations.csv", "markdown": run / "iterations.md", "plot": run / "iterations.png"}
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow(_with_interval(row))
    paths["markdown"].write_text("# DAgger iterations\n\n" + markdown(rows, expert))
    plot(rows, paths["plot"], expert)
    return paths
