"""``mtlfd-dataset``: look at and maintain a demonstration dataset.

mtlfd-dataset info PATH               the card and label statistics as tables
mtlfd-dataset show PATH --out DIR     picture strip + label histograms (PNG)
mtlfd-dataset merge OUT SRC [SRC...]  copy the episodes of shard folders into one dataset
mtlfd-dataset verify PATH             decode every chunk, check shapes, dtypes, finiteness and ranges

A path that is not a readable dataset is one sentence with exit code 2 (``--debug`` for the trace);
``verify`` lists every damaged file and exits with 1 when it finds any.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from mtlfd.cli.errors import run
from mtlfd.data import store

#: Exit code of ``verify`` when it finds damage.
EXIT_DAMAGED = 1


def info(path: str) -> dict[str, Any]:
    """Prints the card and statistics of ``path`` (recomputed from the episodes on disk); returns the card."""
    from rich.console import Console
    from rich.table import Table

    demos = store.DemoStore(path)
    card = {**demos.card, "label_stats": store.label_statistics(demos)}
    lengths = demos.lengths()
    console = Console()
    summary = Table(title=f"dataset {path}", show_header=False)
    sim = card.get("sim") or {}
    rows = {
        "schema version": card["schema_version"],
        "episodes / frames": f"{len(lengths)} / {sum(lengths.values())}",
        "frames per episode": f"min {min(lengths.values())}, max {max(lengths.values())}",
        "frame rate": f"{card.get('frame_rate_hz')} Hz",
        "image (H x W)": "{} x {}".format(*demos.image_shape()),
        "base seed": card.get("base_seed"),
        "town": sim.get("town"),
        "vehicles / pedestrians": f"{sim.get('n_vehicles')} / {sim.get('n_pedestrians')}",
        "camera": (sim.get("sensors") or {}).get("rgb"),
        "noise": sim.get("noise"),
        "expert": sim.get("expert"),
        "generator": card.get("generator"),
        "end reasons": card.get("done_reasons"),
        "sources (episodes / frames)": ", ".join(
            f"{k} {v['episodes']} / {v['frames']}" for k, v in store.source_counts(demos).items()
        ),
        "created / updated": f"{card.get('created')} / {card.get('updated')}",
        "verified": store.verification_status(path, card),
    }
    for key, value in rows.items():
        summary.add_row(key, str(value))
    console.print(summary)
    stats = Table(title="label statistics (fraction of frames)")
    stats.add_column("label")
    stats.add_column("value", justify="right")
    for key, value in card["label_stats"].items():
        if isinstance(value, dict):
            for sub, v in value.items():
                stats.add_row(f"primitive {sub}", f"{v:.3f}")
        elif isinstance(value, float):
            stats.add_row(key, f"{value:.3f}")
        else:
            stats.add_row(key, str(value))
    console.print(stats)
    return card


def show(path: str, out: str, count: int = 8) -> list[Path]:
    """Writes the picture strip and label histograms of ``path`` into ``out``; returns the files."""
    from mtlfd.data.inspect import label_histograms, picture_strip

    demos = store.DemoStore(path)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    return [picture_strip(demos, folder, count), label_histograms(demos, folder)]


def merge(out: str, sources: list[str]) -> dict[str, Any]:
    """Copies every complete episode of ``sources`` into ``out`` (made like them); returns the new card.

    Sources must share the identity (sim config, base seed, annotators), as shards of one plan do;
    an episode index present in ``out`` already is skipped (same seed, same episode).

    Raises:
        DatasetError: a source that is not a dataset (a mistyped path), or one made differently;
            checked for every source before ``out`` is created.
    """
    cards = [store.read_card(source) for source in sources]  # a mistyped source fails here
    card = cards[0]
    made = {k: v for k, v in card.items() if k not in store.SUMMARY_KEYS}  # how the data was made
    for source in sources:
        store.create_store(source, made)  # refuses a source made differently (it exists: not created)
    store.create_store(out, made)
    for source in sources:
        have = store.complete_episodes(out)
        for index, folder in store.complete_episodes(source).items():
            if index in have:
                continue
            tmp = Path(out) / store.PARTIAL / f"{folder.name}.merge"
            shutil.copytree(folder, tmp, dirs_exist_ok=True)
            tmp.rename(Path(out) / store.EPISODES / folder.name)
    return store.refresh_card(out)


def verify(path: str) -> list[str]:
    """Checks every chunk of ``path``, prints the verdict (every problem, one per line), notes it in
    the card (``info`` shows it) and returns the problems."""
    summary, problems = store.verify(path)
    try:
        store.record_verification(path, problems)
    except OSError as err:  # a read-only dataset can still be checked
        print(f"(could not note the verification in {Path(path) / store.CARD}: {err})")
    files = sorted({problem.split(": ")[0] for problem in problems})
    for problem in problems:
        print(problem)
    if problems:
        print(
            f"{path}: {len(problems)} problems in {len(files)} files; "
            "regenerate or delete the damaged episodes"
        )
    else:
        print(
            f"{path}: {summary['episodes']} episodes, {summary['frames']} frames verified: every chunk "
            "decodes, shapes and dtypes match the schema and the card, values are finite and in range"
        )
    return problems


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point; a path that is not a dataset ends with one sentence and exit code 2."""
    parser = argparse.ArgumentParser(prog="mtlfd-dataset", description=__doc__.split("\n")[0])
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show the full trace of an error")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("info", parents=[common], help="print the card and label statistics").add_argument("path")
    show_p = sub.add_parser("show", parents=[common], help="write a picture strip and label histograms")
    show_p.add_argument("path")
    show_p.add_argument("--out", required=True, help="folder for strip.png and histograms.png")
    show_p.add_argument("--count", type=int, default=8, help="frames in the strip")
    merge_p = sub.add_parser("merge", parents=[common], help="merge shard folders into one dataset")
    merge_p.add_argument("out")
    merge_p.add_argument("sources", nargs="+")
    verify_p = sub.add_parser("verify", parents=[common], help="decode and check every chunk, list damage")
    verify_p.add_argument("path")
    args = parser.parse_args(argv)

    def body() -> int:
        if args.command == "info":
            info(args.path)
        elif args.command == "show":
            for file in show(args.path, args.out, args.count):
                print(file)
        elif args.command == "verify":
            return EXIT_DAMAGED if verify(args.path) else 0
        else:
            card = merge(args.out, args.sources)
            print(f"{args.out}: {card['episodes']} episodes, {card['frames']} frames")
        return 0

    code = run("mtlfd-dataset", body, ["--debug"] if args.debug else [])
    if code:
        raise SystemExit(code)


if __name__ == "__main__":
    main()
