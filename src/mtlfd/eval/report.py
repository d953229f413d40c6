"""The ablation report: a Hydra multirun folder -> the paper's Figure 3 plots + a markdown table.

A multirun folder (``python train.py -m fusion=attention,concat aux=full,none seed=0,1,2``) holds one
folder per job with ``.hydra/overrides.yaml`` and a Lightning CSV ``metrics.csv``. Jobs whose
overrides differ only in ``seed`` are one *variant*; each variant becomes one line of each plot (mean
over seeds) with a band from the lowest to the highest seed, as in the paper's Figure 3 (validation
control MSE vs step, primitive accuracy vs step). Closed-loop scores are added per variant when a job
folder holds a ``closed_loop.json`` written by ``mtlfd-evaluate``.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtlfd.eval.metrics import mean_ci95
from mtlfd.names import CONTROLS, PRIMITIVES

_PER_CONTROL = "|".join(CONTROLS)
_PER_PRIMITIVE = "|".join(PRIMITIVES)

#: Figure 3's two curves: report key -> (y label, regexes tried in order on the CSV column names). The
#: exact names come first; the loose ones skip per-control and per-label columns.
CURVES: dict[str, tuple[str, tuple[str, ...]]] = {
    "control_mse": (
        "validation control MSE",
        (r"^val[/_]control[/_]?mse$", rf"^val.*control.*mse(?!.*({_PER_CONTROL}))"),
    ),
    "primitive_acc": (
        "validation primitive accuracy (exact match)",
        (r"^val[/_]primitive[/_]?acc(uracy)?$", rf"^val.*primitive.*(exact|acc)(?!.*({_PER_PRIMITIVE}))"),
    ),
}

CLOSED_LOOP_FILE = "closed_loop.json"
CLOSED_LOOP_KEYS: tuple[str, ...] = ("success", "route_completion", "driving_score", "infractions_per_km")


class ReportError(ValueError):
    """The multirun folder cannot be reported on (missing, empty, or without metrics)."""


@dataclass
class Job:
    """One training job of a multirun: its variant label, seed, metric curves and closed-loop scores."""

    path: Path
    variant: str
    seed: str
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # key -> (steps, values)
    closed_loop: dict[str, float] = field(default_factory=dict)


def read_overrides(job_dir: Path) -> list[str]:
    """The job's Hydra overrides (``.hydra/overrides.yaml``: a YAML list of ``key=value`` strings)."""
    from omegaconf import OmegaConf

    file = job_dir / ".hydra" / "overrides.yaml"
    return [str(item) for item in OmegaConf.load(file)] if file.is_file() else []


def sweep_keys(root: Path) -> frozenset[str]:
    """The keys a multirun swept (``multirun.yaml``: ``hydra.sweeper.params`` and ``a=x,y`` task overrides).

    Empty when the folder has no ``multirun.yaml``; variants are then told apart by the overrides
    that differ between jobs.
    """
    from omegaconf import OmegaConf

    file = root / "multirun.yaml"
    if not file.is_file():
        return frozenset()
    hydra = OmegaConf.load(file).get("hydra") or {}
    keys = set((hydra.get("sweeper") or {}).get("params") or {})
    for item in (hydra.get("overrides") or {}).get("task") or []:
        key, _, value = str(item).partition("=")
        if "," in value or value.startswith(("range(", "choice(", "glob(", "interval(")):
            keys.add(key.lstrip("+~"))
    return frozenset(keys)


def split_variant(
    overrides: Sequence[str], keep: Callable[[str], bool], seed_key: str = "seed"
) -> tuple[str, str]:
    """(variant label, seed) of one job: the label joins the overrides ``keep`` accepts, minus the seed."""
    seed = "0"
    rest = []
    for item in overrides:
        key, _, value = item.partition("=")
        if key.lstrip("+~") == seed_key:
            seed = value
        elif keep(item):
            rest.append(item)
    return (",".join(sorted(rest)) or "default"), seed


def _variant_filter(root: Path, overrides: Mapping[Path, list[str]]) -> Callable[[str], bool]:
    """Keeps the swept keys' overrides (or, without ``multirun.yaml``, those not shared by every job).

    A single job, or a multirun that swept nothing, is labelled by its research choices (the
    registry-backed groups: encoder, fusion, aux, ...) rather than by every override it was given.
    """
    from mtlfd.registries import CONFIG_GROUPS

    swept = sweep_keys(root)
    if swept:
        return lambda item: item.partition("=")[0].lstrip("+~") in swept
    if len(overrides) <= 1:
        return lambda item: item.partition("=")[0].lstrip("+~") in CONFIG_GROUPS
    shared = (
        frozenset.intersection(*map(frozenset, overrides.values())) if len(overrides) > 1 else frozenset()
    )
    return lambda item: not item.startswith("hydra") and item not in shared


def find_column(columns: Sequence[str], patterns: Sequence[str]) -> str | None:
    """The first column matching a pattern (patterns tried in order), or None."""
    for pattern in patterns:
        for column in columns:
            if re.search(pattern, column):
                return column
    return None


def read_curves(
    csv_file: Path, columns: Mapping[str, str | None] | None = None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The Figure 3 curves of one Lightning ``metrics.csv``: key -> (steps, values), gaps dropped.

    Args:
        csv_file: the CSV logger's file (columns ``step``, ``epoch`` and one per logged metric).
        columns: report key -> column name, to override the automatic match of :data:`CURVES`.
    """
    with csv_file.open(newline="") as f:
        rows = list(csv.DictReader(f))
    names = list(rows[0]) if rows else []
    curves = {}
    for key, (_, patterns) in CURVES.items():
        column = (columns or {}).get(key) or find_column(names, patterns)
        if column is None or column not in names:
            continue
        points = sorted(
            (float(r["step"]), float(r[column]))
            for r in rows
            if r.get(column) not in (None, "") and r.get("step")
        )
        if points:
            steps, values = np.asarray(points).T
            curves[key] = (steps, values)
    return curves


def _job_dirs(root: Path) -> list[Path]:
    """Every job folder under ``root`` (a folder holding ``.hydra/``), the root itself included."""
    return sorted(p.parent for p in root.rglob(".hydra") if p.is_dir())


def load_jobs(root: str | Path, columns: Mapping[str, str | None] | None = None) -> list[Job]:
    """Reads every job of a multirun folder.

    Raises:
        ReportError: when the folder is missing, holds no job, or no job has a metrics file with
            the Figure 3 metrics.
    """
    root = Path(root)
    if not root.is_dir():
        raise ReportError(f"multirun folder {root} does not exist; pass the folder `train.py -m` wrote")
    jobs = []
    found = {d: sorted(d.rglob("metrics.csv")) for d in _job_dirs(root)}
    overrides = {d: read_overrides(d) for d, csvs in found.items() if csvs}
    keep = _variant_filter(root, overrides)
    for job_dir, items in overrides.items():
        csvs = found[job_dir]
        variant, seed = split_variant(items, keep)
        job = Job(job_dir, variant, seed, read_curves(csvs[-1], columns))
        closed = job_dir / CLOSED_LOOP_FILE
        if closed.is_file():
            overall = json.loads(closed.read_text())["aggregate"][-1]
            job.closed_loop = {k: float(overall[k]["mean"]) for k in CLOSED_LOOP_KEYS}
        if job.curves:
            jobs.append(job)
    if not jobs:
        raise ReportError(
            f"no training job with a metrics.csv holding validation control MSE or primitive accuracy "
            f"was found under {root}; is it a finished `train.py -m` folder with the CSV logger on?"
        )
    return jobs


def by_variant(jobs: Sequence[Job]) -> dict[str, list[Job]]:
    """Jobs grouped by variant label, in sorted order."""
    groups: dict[str, list[Job]] = {}
    for job in sorted(jobs, key=lambda j: (j.variant, j.seed)):
        groups.setdefault(job.variant, []).append(job)
    return groups


def seed_band(jobs: Sequence[Job], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(steps, mean, low, high) over the seeds of one variant, on the steps every seed logged."""
    curves = [j.curves[key] for j in jobs if key in j.curves]
    if not curves:
        return None
    steps = np.unique(np.concatenate([c[0] for c in curves]))
    steps = steps[(steps >= max(c[0][0] for c in curves)) & (steps <= min(c[0][-1] for c in curves))]
    values = np.stack([np.interp(steps, c[0], c[1]) for c in curves])
    return steps, values.mean(0), values.min(0), values.max(0)


def plot_figure3(jobs: Sequence[Job], out_dir: Path) -> list[Path]:
    """Writes one PNG per Figure 3 curve (``<key>.png``) and returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    groups = by_variant(jobs)
    for key, (label, _) in CURVES.items():
        fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
        drawn = False
        for variant, members in groups.items():
            band = seed_band(members, key)
            if band is None:
                continue
            steps, mean, low, high = band
            (line,) = ax.plot(steps, mean, label=f"{variant} (n={len(members)})")
            ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
            drawn = True
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xlabel("training step")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, title="mean over seeds; band = min..max", title_fontsize=7)
        ax.set_title(label, fontsize=10)
        fig.tight_layout()
        path = out_dir / f"{key}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def _fmt(values: Sequence[float], digits: int = 4) -> str:
    """``mean ± ci95`` (the CI over seeds; just the mean for one seed)."""
    if not values:
        return "–"
    mean, half = mean_ci95(values)
    return f"{mean:.{digits}f}" if math.isnan(half) else f"{mean:.{digits}f} ± {half:.{digits}f}"


def summary_rows(jobs: Sequence[Job]) -> list[dict[str, Any]]:
    """Per variant: seeds, final and best validation control MSE, final primitive accuracy, closed loop."""
    rows = []
    for variant, members in by_variant(jobs).items():
        mse = [j.curves["control_mse"][1] for j in members if "control_mse" in j.curves]
        acc = [j.curves["primitive_acc"][1] for j in members if "primitive_acc" in j.curves]
        row = {
            "variant": variant,
            "seeds": len(members),
            "final_control_mse": [float(v[-1]) for v in mse],
            "best_control_mse": [float(v.min()) for v in mse],
            "final_primitive_acc": [float(v[-1]) for v in acc],
        }
        for key in CLOSED_LOOP_KEYS:
            row[key] = [j.closed_loop[key] for j in members if key in j.closed_loop]
        rows.append(row)
    return rows


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The summary as a markdown table (mean ± 95% CI over seeds)."""
    metric_cols = ["final_control_mse", "best_control_mse", "final_primitive_acc"]
    closed = [k for k in CLOSED_LOOP_KEYS if any(r[k] for r in rows)]
    header = ["variant", "seeds", *metric_cols, *(f"closed-loop {k}" for k in closed)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [row["variant"], str(row["seeds"])]
        cells += [_fmt(row[k]) for k in metric_cols] + [_fmt(row[k], 3) for k in closed]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_report(
    multirun: str | Path,
    out_dir: str | Path,
    columns: Mapping[str, str | None] | None = None,
    wandb: bool = False,
) -> dict[str, Any]:
    """Builds the whole report: PNG plots, ``report.md`` and ``report.json`` in ``out_dir``.

    Returns:
        ``{"plots": [...], "markdown": path, "json": path, "rows": summary rows}``.

    Raises:
        ReportError: (before writing anything) when the folder has nothing to report.
    """
    jobs = load_jobs(multirun, columns)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plots = plot_figure3(jobs, out)
    rows = summary_rows(jobs)
    table = markdown_table(rows)
    md = out / "report.md"
    images = "\n".join(f"![{p.stem}]({p.name})" for p in plots)
    md.write_text(f"# Ablation report: {Path(multirun).resolve()}\n\n{table}\n{images}\n")
    js = out / "report.json"
    js.write_text(json.dumps({"multirun": str(multirun), "rows": rows}, indent=2))
    if wandb:
        _log_wandb(plots, rows)
    return {"plots": plots, "markdown": md, "json": js, "rows": rows}


def _log_wandb(plots: Sequence[Path], rows: Sequence[Mapping[str, Any]]) -> None:
    """Logs the plots and the table to a wandb run (offline unless the user is logged in)."""
    import wandb

    run = wandb.init(project="mtlfd", job_type="report", reinit=True)
    columns = list(rows[0]) if rows else []
    table = wandb.Table(
        columns=columns,
        data=[[json.dumps(r[c]) if isinstance(r[c], list) else r[c] for c in columns] for r in rows],
    )
    run.log({"report/table": table, **{f"report/{p.stem}": wandb.Image(str(p)) for p in plots}})
    run.finish()
