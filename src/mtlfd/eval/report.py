"""The ablation report: a Hydra multirun folder -> the paper's Figure 3 plots + markdown tables.

A multirun folder (``python train.py -m fusion=attention,concat aux=full,none seed=0,1,2``) holds one
folder per job with ``.hydra/overrides.yaml`` and a Lightning CSV ``metrics.csv``. Jobs whose
overrides differ only in ``seed`` are one *variant*; each variant becomes one line of each plot (mean
over seeds) with a band from the lowest to the highest seed, as in the paper's Figure 3 (validation
control MSE vs step, primitive accuracy vs step; the primitive figure adds mean per-label accuracy and
macro-F1, with the label prior's chance level as a dashed line). Closed-loop scores are added per
variant when a job folder holds a ``closed_loop.json`` written by ``mtlfd-evaluate``; the report names
their benchmark version and refuses a folder whose closed-loop results were scored on different ones.

The paper's claims are tested as numbers:

* **lower control MSE**: per-seed *paired* differences between variants that differ in one choice
  (:data:`CONTRASTS`; e.g. full − no-attention = ``fusion: attention − concat`` at ``aux=full``), with
  a 95% t-interval over the seed pairs, the sign count, and a call ("lower" / "higher" when the
  interval excludes 0, else "undecided");
* **converges faster**: steps until val control MSE first reaches 1.1 x the best value any job of the
  grid reached (one target for all, so "reached" means the same level), and the area under the val
  control MSE curve over the step range every job covers, divided by that range (a mean MSE);
* **rates** (success, accuracies) are shown with intervals inside [0, 1]: Wilson / bootstrap over
  closed-loop episodes, and the t-interval over seeds clipped to [0, 1] for validation accuracies.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtlfd.eval.metrics import (
    BINARY_KEYS,
    BOUNDED_KEYS,
    episode_interval,
    mean_ci95,
    paired_difference,
)
from mtlfd.eval.suites import require_one_version, results_version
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

#: Curves read beside :data:`CURVES` (drawn in the primitive figure, not on their own): exact names only.
EXTRA_CURVES: dict[str, tuple[str, tuple[str, ...]]] = {
    "primitive_label_acc": ("mean per-label accuracy", (r"^val[/_]primitive[/_]label[/_]accuracy$",)),
    "primitive_f1": ("macro-F1", (r"^val[/_]primitive[/_]f1$",)),
    "chance_exact": ("chance (exact)", (r"^val[/_]primitive[/_]chance[/_]exact$",)),
    "chance_label_acc": ("chance (per label)", (r"^val[/_]primitive[/_]chance[/_]label[/_]accuracy$",)),
}
#: Panels of the primitive figure: curve key -> the chance curve drawn as its dashed line (or None).
PRIMITIVE_PANELS: dict[str, str | None] = {
    "primitive_acc": "chance_exact",
    "primitive_label_acc": "chance_label_acc",
    "primitive_f1": None,
}
#: "Converged" = val control MSE <= this factor x the best value of the whole grid.
CONVERGENCE_FACTOR = 1.1
#: One-choice contrasts (key, a, b) reported as paired differences a - b over common seeds.
CONTRASTS: tuple[tuple[str, str, str], ...] = (
    ("fusion", "attention", "concat"),
    ("aux", "full", "none"),
    ("fusion", "spatial_attention", "attention"),
    ("fusion", "spatial_attention", "concat"),
    ("fusion", "attention", "concat_wide"),
)
#: The paper's names of two contrasts: (key, a, b, the other overrides) -> name.
PAPER_CONTRASTS: dict[tuple[str, str, str, str], str] = {
    ("fusion", "attention", "concat", "aux=full"): "full − no-attention",
    ("aux", "full", "none", "fusion=attention"): "full − no-aux",
}
#: Per-job numbers compared in pairs (summary row key -> lower is better?).
PAIRED_METRICS: dict[str, bool] = {
    "final_control_mse": True,
    "auc_control_mse": True,
    "steps_to_target": True,
    "final_primitive_acc": False,
    "success": False,
    "driving_score": False,
}

CLOSED_LOOP_FILE = "closed_loop.json"
#: Written per job by ``python -m mtlfd.eval.intervention`` (mode -> val control MSE).
INTERVENTIONS_FILE = "interventions.json"
#: ``mtlfd-evaluate intervention=<mode>`` copies its results into the job as ``closed_loop_<mode>.json``.
CLOSED_LOOP_INTERVENTIONS: tuple[str, ...] = ("gt", "shuffle", "zero")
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
    episodes: list[dict[str, Any]] = field(default_factory=list)  # closed-loop episode rows
    interventions: dict[str, float] = field(default_factory=dict)  # mode -> val control MSE
    closed_interventions: dict[str, float] = field(default_factory=dict)  # mode -> closed-loop success
    parameters: int | None = None  # trainable parameters of the job's network (its saved config)
    benchmark_version: int | None = None  # of the closed-loop scores (one for the whole report)


def parameter_count(job_dir: Path) -> int | None:
    """Trainable parameters of the network a job trained, rebuilt from its ``.hydra/config.yaml``
    (model + aux, so a speed head switched on by ``aux.speed`` counts); None without a readable config."""
    from omegaconf import OmegaConf

    file = job_dir / ".hydra" / "config.yaml"
    if not file.is_file():
        return None
    from mtlfd.models import build_network, count_parameters
    from mtlfd.training.losses import build_weights
    from mtlfd.training.module import resolve_heads
    from mtlfd.training.train import load_components

    load_components()
    cfg = OmegaConf.load(file)
    try:
        model = OmegaConf.to_container(cfg.model, resolve=True)
        aux = OmegaConf.to_container(cfg.aux, resolve=True)
        return count_parameters(build_network(resolve_heads(model, build_weights(aux))))["total"]
    except (KeyError, ValueError, TypeError, AttributeError):
        return None  # a config this version cannot build: the table shows "–"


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
    for key, (_, patterns) in {**CURVES, **EXTRA_CURVES}.items():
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
        ReportError: when the folder is missing, holds no job, no job has a metrics file with the
            Figure 3 metrics, or its closed-loop results were scored on different benchmark versions
            (they would be compared: paired by seed, interventions against their baseline).
    """
    root = Path(root)
    if not root.is_dir():
        raise ReportError(f"multirun folder {root} does not exist; pass the folder `train.py -m` wrote")
    jobs = []
    versions: dict[str, int] = {}  # closed-loop file -> the benchmark version it was scored on
    found = {d: sorted(d.rglob("metrics.csv")) for d in _job_dirs(root)}
    overrides = {d: read_overrides(d) for d, csvs in found.items() if csvs}
    keep = _variant_filter(root, overrides)
    for job_dir, items in overrides.items():
        csvs = found[job_dir]
        variant, seed = split_variant(items, keep)
        job = Job(job_dir, variant, seed, read_curves(csvs[-1], columns))
        job.parameters = parameter_count(job_dir)
        closed = job_dir / CLOSED_LOOP_FILE
        if closed.is_file():
            scored = json.loads(closed.read_text())
            versions[str(closed)] = results_version(scored)
            overall = scored["aggregate"][-1]
            job.closed_loop = {k: float(overall[k]["mean"]) for k in CLOSED_LOOP_KEYS}
            job.episodes = list(scored.get("episodes") or [])
        for mode in CLOSED_LOOP_INTERVENTIONS:
            scored_file = job_dir / f"closed_loop_{mode}.json"
            if scored_file.is_file():
                scored = json.loads(scored_file.read_text())
                versions[str(scored_file)] = results_version(scored)
                job.closed_interventions[mode] = float(scored["aggregate"][-1]["success"]["mean"])
        intervened = job_dir / INTERVENTIONS_FILE
        if intervened.is_file():
            job.interventions = {k: float(v) for k, v in json.loads(intervened.read_text()).items()}
        if job.curves:
            jobs.append(job)
    try:
        version = require_one_version(versions) if versions else None
    except ValueError as error:
        raise ReportError(str(error)) from None
    for job in jobs:
        job.benchmark_version = version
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


def _draw_variants(ax: Any, groups: Mapping[str, Sequence[Job]], key: str) -> bool:
    """One mean line + min..max band per variant on ``ax``; False when no variant has the curve."""
    drawn = False
    for variant, members in groups.items():
        band = seed_band(members, key)
        if band is None:
            continue
        steps, mean, low, high = band
        (line,) = ax.plot(steps, mean, label=f"{variant} (n={len(members)})")
        ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        drawn = True
    return drawn


def chance_level(jobs: Sequence[Job], key: str) -> float | None:
    """The median over jobs of a chance curve's last value (all jobs share the validation labels)."""
    values = [float(j.curves[key][1][-1]) for j in jobs if key in j.curves]
    return float(np.median(values)) if values else None


def plot_figure3(jobs: Sequence[Job], out_dir: Path) -> list[Path]:
    """Writes ``control_mse.png`` and ``primitive_acc.png`` (exact match, mean per-label accuracy and
    macro-F1 panels, each with its chance line where known) and returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = by_variant(jobs)
    figures = {
        "control_mse": ["control_mse"],
        "primitive_acc": [k for k in PRIMITIVE_PANELS if any(k in j.curves for j in jobs)],
    }
    labels = {k: label for k, (label, _) in {**CURVES, **EXTRA_CURVES}.items()}
    paths = []
    for name, keys in figures.items():
        if not keys:
            continue
        fig, axes = plt.subplots(1, len(keys), figsize=(6.4 * len(keys), 4.0), dpi=120, squeeze=False)
        drawn = False
        for ax, key in zip(axes[0], keys, strict=True):
            drawn |= _draw_variants(ax, groups, key)
            chance_key = PRIMITIVE_PANELS.get(key)
            chance = chance_level(jobs, chance_key) if chance_key else None
            if chance is not None:
                ax.axhline(
                    chance,
                    color="grey",
                    linestyle="--",
                    linewidth=1,
                    label=f"chance (label prior) {chance:.3f}",
                )
            ax.set_xlabel("training step")
            ax.set_ylabel(labels[key])
            ax.set_title(labels[key], fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, title="mean over seeds; band = min..max", title_fontsize=7)
        if not drawn:
            plt.close(fig)
            continue
        fig.tight_layout()
        path = out_dir / f"{name}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def area_under_curve(steps: np.ndarray, values: np.ndarray, start: float, stop: float) -> float:
    """Area under a curve between ``start`` and ``stop`` (linear interpolation), divided by the range:
    the curve's mean value there. A single point (or an empty range) reads as its value."""
    if stop <= start or len(steps) < 2:
        return float(np.interp(start, steps, values))
    grid = np.unique(np.concatenate([[start, stop], steps[(steps > start) & (steps < stop)]]))
    y = np.interp(grid, steps, values)
    return float(np.sum((y[1:] + y[:-1]) * np.diff(grid)) / 2.0 / (stop - start))


def steps_to_reach(steps: np.ndarray, values: np.ndarray, target: float) -> float:
    """The first logged step whose value is <= ``target``; ``inf`` when the curve never gets there."""
    hit = np.nonzero(values <= target)[0]
    return float(steps[hit[0]]) if hit.size else math.inf


def convergence(jobs: Sequence[Job], factor: float = CONVERGENCE_FACTOR) -> dict[str, Any]:
    """Per job (by folder): ``steps_to_target`` and ``auc_control_mse`` on one grid-wide footing.

    The target is ``factor`` x the lowest val control MSE of any job; the area is taken over the step
    range every job covers. Returns ``{"target", "range": (start, stop), "jobs": {path: {...}}}``.
    """
    curves = {str(j.path): j.curves["control_mse"] for j in jobs if "control_mse" in j.curves}
    if not curves:
        return {"target": math.nan, "range": (math.nan, math.nan), "jobs": {}}
    target = factor * min(float(v.min()) for _, v in curves.values())
    start = max(float(s[0]) for s, _ in curves.values())
    stop = min(float(s[-1]) for s, _ in curves.values())
    per_job = {
        path: {
            "steps_to_target": steps_to_reach(steps, values, target),
            "auc_control_mse": area_under_curve(steps, values, start, stop),
        }
        for path, (steps, values) in curves.items()
    }
    return {"target": target, "range": (start, stop), "jobs": per_job}


def _pooled_interval(members: Sequence[Job], key: str) -> tuple[float, float, float] | None:
    """(mean, low, high) of a closed-loop score over the pooled episodes of a variant's jobs: Wilson for
    0/1 outcomes, bootstrap for [0, 1] scores; None for other scores or without episode rows."""
    values = [float(e[key]) for j in members for e in j.episodes if key in e]
    if not values or key not in (*BINARY_KEYS, *BOUNDED_KEYS):
        return None
    low, high = episode_interval(key, values)
    return float(np.mean(values)), low, high


def summary_rows(jobs: Sequence[Job]) -> list[dict[str, Any]]:
    """Per variant: seeds, parameters, final / best / area-under-curve val control MSE, steps to the
    convergence target, final primitive accuracies and macro-F1, closed-loop scores (per-seed lists;
    rates also as ``closed_loop_interval`` over the pooled episodes)."""
    conv = convergence(jobs)
    rows = []
    for variant, members in by_variant(jobs).items():

        def last(key: str, members: Sequence[Job] = members) -> list[float]:
            return [float(j.curves[key][1][-1]) for j in members if key in j.curves]

        mse = [j.curves["control_mse"][1] for j in members if "control_mse" in j.curves]
        per_job = [conv["jobs"][str(j.path)] for j in members if str(j.path) in conv["jobs"]]
        row: dict[str, Any] = {
            "variant": variant,
            "seeds": len(members),
            "seed_ids": [j.seed for j in members],
            "parameters": next((j.parameters for j in members if j.parameters is not None), None),
            "final_control_mse": [float(v[-1]) for v in mse],
            "best_control_mse": [float(v.min()) for v in mse],
            "auc_control_mse": [p["auc_control_mse"] for p in per_job],
            "steps_to_target": [p["steps_to_target"] for p in per_job],
            "final_primitive_acc": last("primitive_acc"),
            "final_primitive_label_acc": last("primitive_label_acc"),
            "final_primitive_f1": last("primitive_f1"),
        }
        for key in CLOSED_LOOP_KEYS:
            row[key] = [j.closed_loop[key] for j in members if key in j.closed_loop]
        row["closed_loop_interval"] = {
            key: interval for key in CLOSED_LOOP_KEYS if (interval := _pooled_interval(members, key))
        }
        rows.append(row)
    return rows


def _parse_variant(label: str) -> dict[str, str]:
    """``"aux=full,fusion=attention"`` -> ``{"aux": "full", "fusion": "attention"}``."""
    return dict(item.partition("=")[::2] for item in label.split(",") if "=" in item)


def _per_seed(jobs: Sequence[Job], conv: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """seed -> the :data:`PAIRED_METRICS` of that seed's job (missing ones left out)."""
    out: dict[str, dict[str, float]] = {}
    for job in jobs:
        values: dict[str, float] = dict(conv["jobs"].get(str(job.path), {}))
        if "control_mse" in job.curves:
            curve = job.curves["control_mse"][1]
            values |= {"final_control_mse": float(curve[-1]), "best_control_mse": float(curve.min())}
        if "primitive_acc" in job.curves:
            values["final_primitive_acc"] = float(job.curves["primitive_acc"][1][-1])
        values |= {k: job.closed_loop[k] for k in ("success", "driving_score") if k in job.closed_loop}
        out[job.seed] = values
    return out


def _call(diff: Mapping[str, float], lower_is_better: bool) -> str:
    """The ordering the interval supports: which side is better, or undecided."""
    if diff["n"] < 2 or math.isnan(diff["low"]):
        return "undecided (one pair)"
    if diff["high"] < 0 or diff["low"] > 0:
        a_better = (diff["high"] < 0) == lower_is_better
        return "a better" if a_better else "b better"
    return "undecided"


def paired_rows(
    jobs: Sequence[Job], contrasts: Sequence[tuple[str, str, str]] = CONTRASTS
) -> list[dict[str, Any]]:
    """Per-seed paired differences a − b for every contrast the grid holds (:data:`CONTRASTS`).

    Two variants are paired when they differ only in the contrast's key; their jobs are paired by
    seed. Pairs where a job never reached the convergence target are left out of ``steps_to_target``
    (``n`` says how many remain).
    """
    conv = convergence(jobs)
    members = by_variant(jobs)
    parsed = {label: _parse_variant(label) for label in members}
    rows = []
    for key, a, b in contrasts:
        for label_a, settings in parsed.items():
            if settings.get(key) != a:
                continue
            want = {**settings, key: b}
            label_b = next((lb for lb, s in parsed.items() if s == want), None)
            if label_b is None:
                continue
            rest = ",".join(f"{k}={v}" for k, v in sorted(settings.items()) if k != key)
            name = PAPER_CONTRASTS.get(
                (key, a, b, rest), f"{key}: {a} − {b}" + (f" at {rest}" if rest else "")
            )
            seeds_a, seeds_b = _per_seed(members[label_a], conv), _per_seed(members[label_b], conv)
            common = sorted(set(seeds_a) & set(seeds_b))
            for metric, lower_is_better in PAIRED_METRICS.items():
                pairs = [
                    (seeds_a[s][metric], seeds_b[s][metric])
                    for s in common
                    if metric in seeds_a[s]
                    and metric in seeds_b[s]
                    and math.isfinite(seeds_a[s][metric])
                    and math.isfinite(seeds_b[s][metric])
                ]
                if not pairs:
                    continue
                diff = paired_difference([p[0] for p in pairs], [p[1] for p in pairs])
                rows.append(
                    {
                        "contrast": name,
                        "a": label_a,
                        "b": label_b,
                        "metric": metric,
                        **diff,
                        "call": _call(diff, lower_is_better),
                    }
                )
    return rows


def intervention_rows(jobs: Sequence[Job]) -> list[dict[str, Any]]:
    """Per variant and intervention mode, paired by seed (mean, 95% t-interval, sign count): val control
    MSE under the mode minus without it (offline), and closed-loop success under it minus without it
    (``closed``, where ``mtlfd-evaluate intervention=<mode>`` scored the jobs). A guided network gets a
    lower MSE and a higher success with ``gt``, and the opposite with ``shuffle`` / ``zero``."""
    rows = []
    for variant, members in by_variant(jobs).items():
        offline = [j.interventions for j in members if "none" in j.interventions]
        closed = [j for j in members if "success" in j.closed_loop]
        modes = sorted(
            {m for s in offline for m in s} - {"none"} | {m for j in closed for m in j.closed_interventions}
        )
        for mode in modes:
            row: dict[str, Any] = {"variant": variant, "mode": mode}
            pairs = [(s[mode], s["none"]) for s in offline if mode in s]
            if pairs:
                diff = paired_difference([p[0] for p in pairs], [p[1] for p in pairs])
                row |= {"none_control_mse": float(np.mean([p[1] for p in pairs])), **diff}
            scored = [
                (j.closed_interventions[mode], j.closed_loop["success"])
                for j in closed
                if mode in j.closed_interventions
            ]
            if scored:
                row["closed"] = {
                    "none_success": float(np.mean([p[1] for p in scored])),
                    **paired_difference([p[0] for p in scored], [p[1] for p in scored]),
                }
            rows.append(row)
    return rows


def _paired_cell(diff: Mapping[str, Any] | None, digits: int) -> list[str]:
    """``mean [low, high]`` and ``negative / positive`` of a paired difference (dashes when absent)."""
    if not diff:
        return ["–", "–"]
    ci = "" if math.isnan(diff["low"]) else f" [{diff['low']:+.{digits}f}, {diff['high']:+.{digits}f}]"
    return [f"{diff['mean']:+.{digits}f}{ci}", f"{diff['negative']} / {diff['positive']}"]


def intervention_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The interventions as a markdown table (mode − none, paired by seed; offline and closed loop)."""
    header = [
        "variant",
        "intervention",
        "seeds",
        "val control MSE (none)",
        "MSE: mode − none [95% CI]",
        "lower / higher",
        "closed-loop success (none)",
        "success: mode − none [95% CI]",
        "lower / higher",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        closed = r.get("closed")
        cells = [
            r["variant"],
            r["mode"],
            str(r.get("n", closed["n"] if closed else 0)),
            f"{r['none_control_mse']:.4f}" if "none_control_mse" in r else "–",
            *_paired_cell(r if "mean" in r else None, 5),
            f"{closed['none_success']:.3f}" if closed else "–",
            *_paired_cell(closed, 3),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _fmt(values: Sequence[float], digits: int = 4, rate: bool = False) -> str:
    """``mean ± ci95`` over seeds (just the mean for one seed); a rate as ``mean [low, high]`` with the
    t-interval clipped to [0, 1]."""
    values = [v for v in values if math.isfinite(v)]
    if not values:
        return "–"
    mean, half = mean_ci95(values)
    if math.isnan(half):
        return f"{mean:.{digits}f}"
    if rate:
        return f"{mean:.{digits}f} [{max(0.0, mean - half):.{digits}f}, {min(1.0, mean + half):.{digits}f}]"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def _fmt_steps(values: Sequence[float]) -> str:
    """Steps to the target: mean ± CI over the seeds that reached it, and how many did."""
    reached = [v for v in values if math.isfinite(v)]
    text = _fmt(reached, 0) if reached else "never"
    return f"{text} ({len(reached)}/{len(values)} reached)" if len(reached) < len(values) else text


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The summary as a markdown table: mean ± 95% CI over seeds; rates as mean [95% CI] inside [0, 1]
    (closed-loop success / [0, 1] scores over the pooled episodes when episode rows are there)."""
    metric_cols = ["final_control_mse", "best_control_mse", "auc_control_mse"]
    rate_cols = [
        k
        for k in ("final_primitive_acc", "final_primitive_label_acc", "final_primitive_f1")
        if any(r.get(k) for r in rows)
    ]
    closed = [k for k in CLOSED_LOOP_KEYS if any(r[k] for r in rows)]
    header = [
        "variant",
        "seeds",
        "parameters",
        *metric_cols,
        "steps_to_target",
        *rate_cols,
        *(f"closed-loop {k}" for k in closed),
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        params = row.get("parameters")
        cells = [row["variant"], str(row["seeds"]), "–" if params is None else f"{params:,}"]
        cells += [_fmt(row[k]) for k in metric_cols] + [_fmt_steps(row["steps_to_target"])]
        cells += [_fmt(row[k], 3, rate=True) for k in rate_cols]
        for key in closed:
            pooled = row.get("closed_loop_interval", {}).get(key)
            if pooled:
                cells.append(f"{pooled[0]:.3f} [{pooled[1]:.3f}, {pooled[2]:.3f}]")
            else:
                cells.append(_fmt(row[key], 3, rate=key in (*BINARY_KEYS, *BOUNDED_KEYS)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def paired_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The paired differences as a markdown table (a − b, 95% t-interval over seed pairs, signs, call)."""
    header = ["contrast (a − b)", "metric", "pairs", "mean difference [95% CI]", "a<b / a>b", "call"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        digits = 0 if r["metric"] == "steps_to_target" else 4
        ci = "" if math.isnan(r["low"]) else f" [{r['low']:.{digits}f}, {r['high']:.{digits}f}]"
        cells = [
            r["contrast"],
            r["metric"],
            str(r["n"]),
            f"{r['mean']:+.{digits}f}{ci}",
            f"{r['negative']} / {r['positive']}",
            r["call"],
        ]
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
        ``{"plots": [...], "markdown": path, "json": path, "rows": summary rows, "paired": paired
        difference rows, "convergence": {"target", "range"}}``.

    Raises:
        ReportError: (before writing anything) when the folder has nothing to report, or closed-loop
            results of different benchmark versions.
    """
    jobs = load_jobs(multirun, columns)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plots = plot_figure3(jobs, out)
    rows = summary_rows(jobs)
    paired = paired_rows(jobs)
    conv = convergence(jobs)
    target, (start, stop) = conv["target"], conv["range"]
    notes = (
        f"mean ± 95% CI over seeds (t); rates: mean [95% CI] inside [0, 1]. steps_to_target: first step "
        f"with val control MSE <= {CONVERGENCE_FACTOR} x the grid's best = {target:.4f}; auc_control_mse: "
        f"mean val control MSE over steps {start:.0f}..{stop:.0f} (the range every job covers).\n"
    )
    version = next((j.benchmark_version for j in jobs if j.benchmark_version is not None), None)
    if version is not None:
        notes += f"Closed-loop scores: benchmark v{version} (`mtlfd.eval.suites.BENCHMARK_VERSION`).\n"
    sections = [f"# Ablation report: {Path(multirun).resolve()}\n", markdown_table(rows), notes]
    if paired:
        sections += [
            "## Paired differences (same seeds)\n",
            paired_table(paired),
            "a better / b better: the 95% interval excludes 0 (lower MSE, steps and area are better; "
            "higher accuracy, success and driving score are better); undecided otherwise.\n",
        ]
    interventions = intervention_rows(jobs)
    if interventions:
        sections += [
            "## Interventions on the control path (val control MSE, closed-loop success)\n",
            intervention_table(interventions),
            "gt: the labels feed the control path; shuffle: another frame's labels; zero: zeros. Offline "
            "on the validation split (`python -m mtlfd.eval.intervention`), closed loop on the suite "
            "(`mtlfd-evaluate intervention=<mode>`). Guided: gt lowers the MSE and raises the success, "
            "shuffle / zero do the opposite.\n",
        ]
    sections.append("\n".join(f"![{p.stem}]({p.name})" for p in plots) + "\n")
    md = out / "report.md"
    md.write_text("\n".join(sections))
    js = out / "report.json"
    payload = {
        "benchmark_version": version,
        "interventions": interventions,
        "multirun": str(multirun),
        "rows": rows,
        "paired": paired,
        "convergence": {"target": target, "range": [start, stop]},
    }
    js.write_text(json.dumps(_strict(payload), indent=2, default=_json_number))
    if wandb:
        _log_wandb(plots, rows, out)
    return {"plots": plots, "markdown": md, "json": js, "rows": rows, "paired": paired, "convergence": conv}


def _strict(value: Any) -> Any:
    """``value`` with every non-finite float (a target never reached: inf) as ``None``: strict JSON."""
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    return value


def _json_number(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def _log_wandb(plots: Sequence[Path], rows: Sequence[Mapping[str, Any]], out_dir: Path) -> Any:
    """Logs the plots and the table to a wandb run (offline unless the user is logged in); returns the run."""
    import wandb

    from mtlfd.training.loggers import wandb_mode

    # WANDB_DIR wins; else the run folder goes next to the report, not into whatever the cwd is
    run = wandb.init(
        project="mtlfd",
        job_type="report",
        dir=os.environ.get("WANDB_DIR") or str(out_dir),
        mode=wandb_mode(),
        reinit="finish_previous",
    )
    columns = list(rows[0]) if rows else []
    table = wandb.Table(
        columns=columns,
        data=[
            [json.dumps(_strict(r[c])) if isinstance(r[c], list | dict) else r[c] for c in columns]
            for r in rows
        ],
    )
    run.log({"report/table": table, **{f"report/{p.stem}": wandb.Image(str(p)) for p in plots}})
    run.finish()
    return run
