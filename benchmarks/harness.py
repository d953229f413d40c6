"""The harness every speed benchmark in ``benchmarks/`` shares: arguments, timing, and its results.

A benchmark script imports it as ``import harness`` (Python puts the script's folder on
``sys.path``) and gets:

* :func:`parser`: an ``argparse`` parser described by the script's docstring, with ``--out`` (the
  results folder, default ``benchmarks/results``) and ``--threads`` (torch threads, default 1);
* :func:`set_threads`: torch's thread count (onnxruntime sessions follow it);
* :class:`Stopwatch` and :func:`interleaved`: wall and process-CPU time of calls, interleaved
  across the variants being compared so that every variant sees the same machine load (the
  machine is shared, so ratios measured this way are the figures to trust);
* :func:`machine`: what the figures were measured on;
* :func:`table` and :func:`write`: ``<out>/<stem>.json`` and ``<out>/<stem>.md``, the table
  ``benchmarks/collect.py`` copies into ``docs/speed.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Where each benchmark's current figure lives.
RESULTS = Path(__file__).resolve().parent / "results"


def parser(doc: str | None, threads: bool = True) -> argparse.ArgumentParser:
    """An argument parser described by the first line of ``doc`` (the script's ``__doc__``), with
    ``--out`` (results folder) and, unless ``threads`` is false (a GPU benchmark that leaves the
    host's threads alone), ``--threads`` (torch threads, 1 so that CPU figures are per core)."""
    result = argparse.ArgumentParser(description=(doc or "").strip().split("\n")[0])
    result.add_argument("--out", type=Path, default=RESULTS, help="results folder (default: %(default)s)")
    if threads:
        result.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    return result


def set_threads(threads: int) -> None:
    """Pins torch's intra-op threads; onnxruntime sessions (``ExportedModel``) follow torch's setting."""
    import torch

    torch.set_num_threads(threads)


class Stopwatch:
    """Wall and process-CPU time of a ``with`` block, in milliseconds (``wall_ms``, ``cpu_ms``).

    Process CPU time counts only this process, so it stays close to the code's own cost when other
    jobs share the cores; wall time also holds what they took from it.
    """

    wall_ms: float
    cpu_ms: float

    def __enter__(self) -> Stopwatch:
        self._wall, self._cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall_ms = (time.perf_counter() - self._wall) * 1e3
        self.cpu_ms = (time.process_time() - self._cpu) * 1e3


@dataclass
class Timings:
    """One variant's timed calls: ms per call (wall and process CPU) and what each call returned."""

    wall_ms: list[float] = field(default_factory=list)
    cpu_ms: list[float] = field(default_factory=list)
    outputs: list[Any] = field(default_factory=list)

    @property
    def median_wall_ms(self) -> float:
        """Median wall ms per call."""
        return statistics.median(self.wall_ms)

    @property
    def median_cpu_ms(self) -> float:
        """Median process-CPU ms per call."""
        return statistics.median(self.cpu_ms)


def interleaved(
    calls: Mapping[str, Callable[[int], Any]],
    repeats: int,
    warmup: int = 0,
    sync: Callable[[], None] = lambda: None,
    alternate: bool = False,
) -> dict[str, Timings]:
    """Times ``warmup + repeats`` rounds in which every call runs once, in turn, so that each
    variant sees the same machine load; the first ``warmup`` rounds are not recorded.

    Args:
        calls: ``{variant: fn(round)}``; ``fn`` gets the round's index (0-based, warm-up rounds
            included), so that a variant can step through its own inputs.
        repeats: recorded rounds.
        warmup: rounds run first and discarded (caches, lazy initialisation, autotuning).
        sync: called after each call, inside its timing (``torch.cuda.synchronize`` on a GPU).
        alternate: reverse the order of the calls every other round, so that no variant always
            runs first (for calls long enough to heat caches or to see the load change).

    Returns:
        ``{variant: Timings}``, ``repeats`` entries each.
    """
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats must be >= 1 and warmup >= 0, got repeats={repeats}, warmup={warmup}")
    timings = {name: Timings() for name in calls}
    names = list(calls)
    for index in range(warmup + repeats):
        for name in names[::-1] if alternate and index % 2 else names:
            with Stopwatch() as watch:
                output = calls[name](index)
                sync()
            if index >= warmup:
                timings[name].wall_ms.append(watch.wall_ms)
                timings[name].cpu_ms.append(watch.cpu_ms)
                timings[name].outputs.append(output)
    return timings


def machine(**extra: Any) -> dict[str, Any]:
    """What a figure was measured on: processor, cores, Python, the 1-minute load average (other
    jobs sharing the CPU) and the caller's ``extra`` entries (threads, library versions, ...)."""
    return {
        "machine": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        **extra,
    }


def table(
    header: Sequence[str], rows: Iterable[Sequence[Any]], align: Sequence[str] | None = None
) -> list[str]:
    """A markdown table's lines; ``align`` holds one ``---`` / ``---:`` per column (default ``---``)."""
    align = align or ["---"] * len(header)
    if len(align) != len(header):
        raise ValueError(f"{len(header)} columns but {len(align)} alignments")
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    for row in rows:
        cells = list(row)
        if len(cells) != len(header):
            raise ValueError(f"a row has {len(cells)} cells for {len(header)} columns: {cells}")
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return lines


def write(
    out: Path, stem: str, payload: Mapping[str, Any], markdown: str | Sequence[str]
) -> tuple[Path, Path]:
    """Writes ``out/stem.json`` (``payload``, indented) and ``out/stem.md`` (``markdown``, text or
    lines, ending in one newline), prints the markdown, and returns both paths."""
    text = markdown if isinstance(markdown, str) else "\n".join(markdown)
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out / f"{stem}.json", out / f"{stem}.md"
    json_path.write_text(json.dumps(payload, indent=2, default=float))
    md_path.write_text(text.rstrip("\n") + "\n")
    print(text.rstrip("\n"))
    return json_path, md_path


def git(root: Path, *argv: str) -> str:
    """``git -C root argv`` stripped stdout (raises on a failing command): the benchmarks that check
    out a baseline commit into a temporary worktree."""
    return subprocess.run(
        ["git", "-C", str(root), *argv], capture_output=True, text=True, check=True
    ).stdout.strip()
