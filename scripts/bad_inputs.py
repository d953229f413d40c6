"""Tries bad inputs on every console script, as a new user would, and writes docs/reliability.md.

    .venv/bin/python scripts/bad_inputs.py                       # every case -> docs/reliability.md
    .venv/bin/python scripts/bad_inputs.py --only train_lr,dataset_verify_nan   # a few, printed only
    .venv/bin/python scripts/bad_inputs.py --only train_lr --update   # rerun those rows of the page

Each case runs one command in a fresh process and records what it printed, its exit code and how
long it took. A user error must be one line on stderr with exit code 2, before any work starts;
``mtlfd-dataset verify`` on a damaged dataset lists every damaged file and exits with 1. The
fixtures (a tiny generated dataset, damaged copies of it, a 2-step checkpoint and broken copies of
that) are made first in ``--work``. ``tests/test_bad_inputs.py`` runs a handful of the cases.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULES = {
    "mtlfd-train": "mtlfd.cli.train",
    "mtlfd-generate": "mtlfd.cli.generate",
    "mtlfd-evaluate": "mtlfd.cli.evaluate",
    "mtlfd-report": "mtlfd.cli.report",
    "mtlfd-dataset": "mtlfd.cli.dataset",
}
CAMERA = "++sim.sensors.rgb={type:front_camera,width:64,height:36,fov_deg:100.0}"
#: A 2-step CPU training on the good dataset (what a train case adds to its bad override).
TRAIN = (
    "data.history=2",
    "encoder=small_cnn",
    "encoder.channels=[8,8,8,8,8]",
    "model.feature_dim=16",
    "data.batch_size=2",
    "data.val_fraction=0.2",
    "trainer=cpu",
    "trainer.max_steps=2",
    "trainer.val_check_interval=2",
    "trainer.enable_progress_bar=false",
    "sim=tiny",
    CAMERA,
)
GOOD_DATA = ("data.path={work}/good", "data.generate=null")
EVAL = ("suite=tiny", "workers=1", "progress=false")


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv`` starts with the console script; ``{work}`` is the fixtures folder."""

    id: str
    what: str
    argv: tuple[str, ...]
    expect: str  # a piece of the line it must print
    code: int = 2

    def command(self, work: Path) -> list[str]:
        return [arg.replace("{work}", str(work)) for arg in self.argv]


def _train(case_id: str, what: str, expect: str, *bad: str, data: tuple[str, ...] = GOOD_DATA) -> Case:
    return Case(
        case_id, what, ("mtlfd-train", *TRAIN, *data, *bad, f"hydra.run.dir={{work}}/runs/{case_id}"), expect
    )


CASES: tuple[Case, ...] = (
    # --- training configs
    _train(
        "train_batch_size",
        "batch size 0 (before generation)",
        "data.batch_size must be >= 1",
        "data.batch_size=0",
        data=("data.path={work}/not_yet", "data=tiny"),
    ),
    _train("train_lr", "negative learning rate", "optimizer.lr must be > 0", "optimizer.lr=-1"),
    _train("train_encoder", "unknown encoder option", "Could not find 'encoder/nope'", "encoder=nope"),
    _train(
        "train_fusion_key",
        "misspelt fusion key",
        "Could not override 'fusion.embed_dimm'",
        "fusion.embed_dimm=8",
    ),
    _train(
        "train_trainer_key",
        "unknown trainer key (appended)",
        "unknown trainer keys ['max_stepz']",
        "+trainer.max_stepz=3",
    ),
    _train("train_accelerator", "accelerator this machine lacks", "trainer:", "trainer.accelerator=tpu"),
    _train("train_precision", "unknown precision", "trainer:", "trainer.precision=13"),
    _train(
        "train_sim",
        "negative vehicle count (sim checked before generation)",
        "n_vehicles must be non-negative",
        "sim.n_vehicles=-3",
        data=("data.path={work}/not_yet", "data=tiny"),
    ),
    _train(
        "train_camera",
        "camera field of view of 200 deg",
        "fov_deg must be in (0, 180)",
        "sim.sensors.rgb.fov_deg=200",
        data=("data.path={work}/not_yet", "data=tiny"),
    ),
    _train(
        "train_not_dataset",
        "data.path is a folder that is not a dataset",
        "is not an mtlfd dataset",
        data=("data.path={work}/not_a_dataset", "data=tiny"),
    ),
    _train(
        "train_missing_data",
        "missing dataset, generation off",
        "does not exist and generation is disabled",
        data=("data.path={work}/nowhere", "data.generate=null"),
    ),
    _train("train_feature_dim", "non-integer feature width", "model:", "model.feature_dim=abc"),
    _train("train_embed_negative", "negative fusion width", "model:", "fusion.embed_dim=-4", "fusion=concat"),
    _train("train_alpha", "negative loss weight", "loss weight alpha=-1 must be >= 0", "aux.alpha=-1"),
    _train(
        "train_val_fraction", "val_fraction 1.5", "val_fraction must be in [0, 1)", "data.val_fraction=1.5"
    ),
    _train(
        "train_history",
        "model.history differs from data.history",
        "does not match data.history",
        "model.history=3",
    ),
    _train(
        "train_data_key",
        "unknown data key (appended)",
        "unknown data keys ['batchsize']",
        "+data.batchsize=4",
    ),
    _train(
        "train_ckpt",
        "resume from a checkpoint that does not exist",
        "does not exist; pass a .ckpt file",
        "ckpt_path={work}/nope.ckpt",
    ),
    _train(
        "train_nan_data",
        "dataset with a NaN affordance",
        "array 'affordances' holds non-finite values",
        data=("data.path={work}/nan_affordance", "data.generate=null"),
    ),
    _train(
        "train_inf_data",
        "dataset with an infinite control",
        "array 'controls' holds non-finite values",
        data=("data.path={work}/inf_control", "data.generate=null"),
    ),
    _train(
        "train_truncated",
        "dataset with a truncated chunk",
        "chunk is corrupt or truncated",
        data=("data.path={work}/truncated_chunk", "data.generate=null"),
    ),
    _train(
        "train_deleted_array",
        "dataset with a deleted array",
        "has no arrays ['affordances']",
        data=("data.path={work}/deleted_array", "data.generate=null"),
    ),
    # --- generation
    Case("generate_episodes", "zero episodes", ("mtlfd-generate", "episodes=0"), "episodes must be > 0"),
    Case("generate_workers", "zero workers", ("mtlfd-generate", "workers=0"), "workers must be >= 1"),
    Case(
        "generate_annotator",
        "unknown annotator",
        ("mtlfd-generate", "annotators={nope:{}}"),
        "unknown annotator 'nope'",
    ),
    Case(
        "generate_record_hz",
        "record rate above the physics rate",
        ("mtlfd-generate", "sim.record_hz=50"),
        "sim:",
    ),
    Case(
        "generate_not_dataset",
        "target folder holds other files",
        ("mtlfd-generate", "path={work}/not_a_dataset"),
        "is not an mtlfd dataset",
    ),
    Case(
        "generate_other_sim",
        "resume a dataset with another sim config",
        ("mtlfd-generate", "data=tiny", "sim=tiny", CAMERA, "sim.n_vehicles=3", "path={work}/good"),
        "was made with different sim",
    ),
    # --- datasets
    Case(
        "dataset_info_missing",
        "info on a path that does not exist",
        ("mtlfd-dataset", "info", "{work}/nowhere"),
        "the folder does not exist",
    ),
    Case(
        "dataset_info_no_card",
        "info on a dataset whose card was deleted",
        ("mtlfd-dataset", "info", "{work}/no_card"),
        "card.json is missing",
    ),
    Case(
        "dataset_info_bad_card",
        "info on a corrupt card",
        ("mtlfd-dataset", "info", "{work}/corrupt_card"),
        "is not valid JSON",
    ),
    Case(
        "dataset_info_version",
        "info on another schema version",
        ("mtlfd-dataset", "info", "{work}/old_version"),
        "has schema version 0",
    ),
    Case(
        "dataset_info_truncated",
        "info on a dataset with a truncated frame chunk (info reads labels only)",
        ("mtlfd-dataset", "info", "{work}/truncated_chunk"),
        "not verified (run mtlfd-dataset verify PATH)",
        code=0,
    ),
    Case(
        "dataset_verify_truncated",
        "verify: truncated chunk",
        ("mtlfd-dataset", "verify", "{work}/truncated_chunk"),
        "chunk is corrupt or truncated",
        code=1,
    ),
    Case(
        "dataset_verify_deleted",
        "verify: deleted array",
        ("mtlfd-dataset", "verify", "{work}/deleted_array"),
        "array is missing",
        code=1,
    ),
    Case(
        "dataset_verify_nan",
        "verify: NaN affordance",
        ("mtlfd-dataset", "verify", "{work}/nan_affordance"),
        "non-finite values at frame 3",
        code=1,
    ),
    Case(
        "dataset_verify_range",
        "verify: steer of 3 (outside [-1, 1])",
        ("mtlfd-dataset", "verify", "{work}/steer_range"),
        "steer outside [-1.0, 1.0]",
        code=1,
    ),
    Case(
        "dataset_verify_missing_chunk",
        "verify: deleted chunk file",
        ("mtlfd-dataset", "verify", "{work}/missing_chunk"),
        "chunk file is missing",
        code=1,
    ),
    Case(
        "dataset_merge_typo",
        "merge with a mistyped source",
        ("mtlfd-dataset", "merge", "{work}/merged", "{work}/good", "{work}/goood"),
        "no dataset at",
    ),
    # --- checkpoints and suites
    Case(
        "evaluate_ckpt_missing",
        "checkpoint that does not exist",
        ("mtlfd-evaluate", *EVAL, "checkpoint={work}/nope.ckpt"),
        "does not exist",
    ),
    Case(
        "evaluate_ckpt_truncated",
        "truncated checkpoint",
        ("mtlfd-evaluate", *EVAL, "checkpoint={work}/truncated.ckpt"),
        "cannot be read",
    ),
    Case(
        "evaluate_ckpt_encoder",
        "checkpoint whose config names another encoder",
        ("mtlfd-evaluate", *EVAL, "checkpoint={work}/wrong_encoder.ckpt"),
        "checkpoint",
    ),
    Case(
        "evaluate_ckpt_text",
        "a text file as checkpoint",
        ("mtlfd-evaluate", *EVAL, "checkpoint={work}/notes.ckpt"),
        "cannot be read",
    ),
    Case("evaluate_suite", "unknown suite", ("mtlfd-evaluate", "suite=nope"), "Could not find 'suite/nope'"),
    Case(
        "evaluate_workers",
        "zero workers",
        ("mtlfd-evaluate", "suite=tiny", "workers=0"),
        "workers must be >= 1",
    ),
    Case(
        "evaluate_policy",
        "unknown policy",
        ("mtlfd-evaluate", "suite=tiny", "policy=human"),
        "policy must be",
    ),
    # --- reports
    Case(
        "report_no_multirun",
        "no multirun folder given",
        ("mtlfd-report",),
        "pass the training multirun folder",
    ),
    Case(
        "report_missing",
        "multirun folder that does not exist",
        ("mtlfd-report", "multirun={work}/nowhere"),
        "nowhere",
    ),
    Case(
        "report_not_multirun",
        "a dataset folder as multirun",
        ("mtlfd-report", "multirun={work}/good"),
        "good",
    ),
    # --- added with the _target_ optimizer groups and the registry's option check
    _train(
        "train_optimizer_target",
        "optimizer class that does not exist",
        "optimizer._target_ 'torch.optim.Adamm' is not a torch.optim",
        "optimizer._target_=torch.optim.Adamm",
    ),
    _train(
        "train_fusion_option",
        "misspelt fusion option",
        "fusion 'attention' has no option 'slot'",
        "+fusion.slot=8",
    ),
    Case(
        "generate_expert_option",
        "expert option the human driver does not take",
        ("mtlfd-generate", "sim=tiny", "~sim.expert", "+sim.expert={type:human,version:3}"),
        "expert 'human' has no option 'version'",
    ),
    Case(
        "generate_no_primitives",
        "annotators without the primitives",
        ("mtlfd-generate", "annotators={}"),
        "lack 'primitives'",
    ),
    Case(
        "evaluate_intervention",
        "intervention without a checkpoint",
        ("mtlfd-evaluate", "suite=tiny", "intervention=gt"),
        "intervention=gt feeds a network's control path: set checkpoint=PATH",
    ),
    Case(
        "train_split_views",
        "the focus view's encoder on a single-view camera (before generation)",
        (
            "mtlfd-train",
            "sim=tiny",
            "data=tiny",
            "data.path={work}/not_yet",
            "encoder=split_views",
            "hydra.run.dir={work}/runs/train_split_views",
        ),
        "encoder=split_views encodes the two views of a focus camera",
    ),
)


def _run(argv: list[str], timeout: int = 300) -> tuple[subprocess.CompletedProcess, float]:
    command = [sys.executable, "-m", MODULES[argv[0]], *argv[1:]] if argv[0] in MODULES else argv
    start = time.perf_counter()
    run = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    return run, time.perf_counter() - start


def _copy(work: Path, name: str) -> Path:
    target = work / name
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(work / "good", target)
    return target / "episodes" / "ep_000000"


def _set(folder: Path, key: str, index: tuple, value: float) -> None:
    import zarr

    array = zarr.open_array(folder / key, mode="r+")
    array[index] = value


def _cut(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: max(1, path.stat().st_size // 3)])


#: name -> how a copy of the good dataset is damaged.
DAMAGE: dict[str, Callable[[Path], None]] = {
    "truncated_chunk": lambda ep: _cut(ep / "rgb" / "c" / "0" / "0" / "0" / "0"),
    "missing_chunk": lambda ep: (ep / "speed" / "c" / "0").unlink(),
    "deleted_array": lambda ep: shutil.rmtree(ep / "affordances"),
    "nan_affordance": lambda ep: _set(ep, "affordances", (3, 0), float("nan")),
    "inf_control": lambda ep: _set(ep, "controls", (2, 1), float("inf")),
    "steer_range": lambda ep: _set(ep, "controls", (4, 0), 3.0),
    "no_card": lambda ep: (ep.parents[1] / "card.json").unlink(),
    "corrupt_card": lambda ep: (ep.parents[1] / "card.json").write_text("{not json"),
    "old_version": lambda ep: (ep.parents[1] / "card.json").write_text(json.dumps({"schema_version": 0})),
}


def make_fixtures(work: Path, with_checkpoint: bool = True) -> None:
    """The good dataset (2 tiny episodes), its damaged copies and, optionally, checkpoints."""
    work.mkdir(parents=True, exist_ok=True)
    if not (work / "good" / "card.json").is_file():
        run, _ = _run(
            [
                "mtlfd-generate",
                "data=tiny",
                "sim=tiny",
                CAMERA,
                "episodes=2",
                "frames=null",
                "max_frames=12",
                "progress=false",
                f"path={work}/good",
            ]
        )
        if run.returncode != 0:
            raise SystemExit(f"could not generate the fixture dataset:\n{run.stderr[-2000:]}")
    for name, damage in DAMAGE.items():
        damage(_copy(work, name))
    (work / "not_a_dataset").mkdir(exist_ok=True)
    (work / "not_a_dataset" / "notes.txt").write_text("not a dataset")
    (work / "notes.ckpt").write_text("a text file, not a checkpoint")
    if not with_checkpoint:
        return
    last = work / "runs" / "fixture" / "checkpoints" / "last.ckpt"
    if not last.is_file():
        run, _ = _run(
            [
                "mtlfd-train",
                *TRAIN,
                *(a.replace("{work}", str(work)) for a in GOOD_DATA),
                f"hydra.run.dir={work}/runs/fixture",
            ]
        )
        if run.returncode != 0:
            raise SystemExit(f"could not train the fixture checkpoint:\n{run.stderr[-2000:]}")
    _cut_copy = work / "truncated.ckpt"
    shutil.copy(last, _cut_copy)
    _cut(_cut_copy)
    import torch

    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    ckpt["hyper_parameters"]["model"]["encoder"] = {"type": "resnet18"}
    torch.save(ckpt, work / "wrong_encoder.ckpt")


#: Log lines (Lightning's ``INFO: GPU available ...``, Hydra's ``[time][logger][INFO]``): not the error.
LOG_LINE = re.compile(r"^(INFO|WARNING|DEBUG):|^\[\d{4}-\d\d-\d\d ")


def printed(run: subprocess.CompletedProcess) -> list[str]:
    """What the user reads: stderr's lines, else stdout's (log lines of the run left out)."""
    lines = [line for line in run.stderr.splitlines() if line.strip() and not LOG_LINE.match(line)]
    return lines or [line for line in run.stdout.splitlines() if line.strip()]


def try_case(case: Case, work: Path) -> dict:
    """Runs one case; returns its row (printed lines, exit code, seconds, whether it met the bar)."""
    run, seconds = _run(case.command(work))
    lines = printed(run)
    if case.code == 0:  # a command that works: show the line that answers the question
        lines = [" ".join(line.replace("│", " ").split()) for line in lines if case.expect in line]
    one_line = (
        len([line for line in run.stderr.splitlines() if line.strip() and not LOG_LINE.match(line)]) == 1
    )
    ok = run.returncode == case.code and any(case.expect in line for line in lines)
    if case.code == 2:
        ok = ok and one_line
    return {"case": case, "lines": lines, "code": run.returncode, "seconds": seconds, "ok": ok}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table(rows: list[dict], work: Path) -> str:
    head = ["| # | bad input | command | what it printed | exit | s |", "|---|---|---|---|---|---|"]
    body = []
    for row in rows:
        case = row["case"]
        i = CASES.index(case) + 1
        shown = [
            a for a in case.command(work) if a not in TRAIN and a not in EVAL and not a.startswith("hydra.")
        ]
        command = " ".join(shown).replace(str(work), "W")
        lines = [line.replace(str(work), "W") for line in row["lines"]]
        text = "<br>".join(_cell(line) for line in lines[:6]) + (
            f"<br>(+{len(lines) - 6} lines)" if len(lines) > 6 else ""
        )
        mark = "" if row["ok"] else " **(!)**"
        cells = [
            str(i),
            case.what + mark,
            f"`{_cell(command)}`",
            text,
            str(row["code"]),
            f"{row['seconds']:.1f}",
        ]
        body.append(f"| {' | '.join(cells)} |")
    return "\n".join(head + body)


BEGIN, END = "<!-- bad_inputs.py: begin -->", "<!-- bad_inputs.py: end -->"


def write_table(page: Path, rows: list[dict], work: Path, minutes: float, update: bool = False) -> None:
    """Replaces the generated part of ``page`` (between :data:`BEGIN` and :data:`END`) with the table.

    With ``update`` only the rows of ``rows`` are replaced; the others are kept from the page.
    """
    text = page.read_text()
    head, rest = text.split(BEGIN, 1)
    old, tail = rest.split(END, 1)
    lines = {int(line.split("|")[1]): line for line in old.splitlines() if re.match(r"^\| \d+ \|", line)}
    fresh = table(rows, work).splitlines()
    lines.update({int(line.split("|")[1]): line for line in fresh[2:]})
    if not update:
        lines = {int(line.split("|")[1]): line for line in fresh[2:]}
    failed = [CASES[n - 1].id for n, line in sorted(lines.items()) if "**(!)**" in line]
    note = f"Cases marked **(!)** missed that bar: {', '.join(failed)}." if failed else "Every case met it."
    when = (
        f"rows {', '.join(str(CASES.index(r['case']) + 1) for r in rows)} rerun with --update"
        if update
        else f"{minutes:.0f} min on 2 cores"
    )
    summary = f"{len(lines)} cases, {len(lines) - len(failed)} met the bar ({when}). {note}"
    body = "\n".join([*fresh[:2], *(lines[n] for n in sorted(lines))])
    page.write_text(f"{head}{BEGIN}\n{summary}\n\n{body}\n{END}{tail}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--work", type=Path, default=ROOT / "outputs" / "bad_inputs", help="fixtures folder")
    parser.add_argument("--only", default="", help="comma-separated case ids (then no page is written)")
    parser.add_argument(
        "--update", action="store_true", help="with --only: rewrite just those rows of the page"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "reliability.md")
    args = parser.parse_args()
    chosen = [c for c in CASES if not args.only or c.id in args.only.split(",")]
    start = time.perf_counter()
    make_fixtures(args.work.resolve(), with_checkpoint=any(c.id.startswith("evaluate_ckpt") for c in chosen))
    rows = []
    for case in chosen:
        rows.append(try_case(case, args.work.resolve()))
        row = rows[-1]
        print(
            f"{'ok ' if row['ok'] else 'BAD'} {case.id:30s} exit {row['code']} {row['seconds']:5.1f}s  "
            f"{row['lines'][-1] if row['lines'] else ''}"[:200]
        )
    failed = [r["case"].id for r in rows if not r["ok"]]
    if not args.only or args.update:
        write_table(
            args.out, rows, args.work.resolve(), (time.perf_counter() - start) / 60, update=bool(args.only)
        )
        print(f"wrote {args.out} ({len(rows)} cases, {len(failed)} missed the bar)")
    raise SystemExit(1 if failed else 0)


if __name__ == "__main__":
    main()
