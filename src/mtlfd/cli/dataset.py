"""``mtlfd-dataset``: look at and maintain a demonstration dataset.

mtlfd-dataset info PATH               the card and label statistics as tables
mtlfd-dataset show PATH --out DIR     picture strip + label histograms (PNG)
mtlfd-dataset merge OUT SRC [SRC...]  copy the episodes of shard folders into one dataset
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import Any

from mtlfd.data import store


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
        "created / updated": f"{card.get('created')} / {card.get('updated')}",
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
    """
    card = store.read_card(sources[0])
    made = {k: v for k, v in card.items() if k not in store.SUMMARY_KEYS}  # how the data was made
    store.create_store(out, made)
    for source in sources:
        store.create_store(source, made)  # refuses a source made differently
        have = store.complete_episodes(out)
        for index, folder in store.complete_episodes(source).items():
            if index in have:
                continue
            tmp = Path(out) / store.PARTIAL / f"{folder.name}.merge"
            shutil.copytree(folder, tmp, dirs_exist_ok=True)
            tmp.rename(Path(out) / store.EPISODES / folder.name)
    return store.refresh_card(out)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point; a dataset problem ends with one sentence and exit code 1."""
    parser = argparse.ArgumentParser(prog="mtlfd-dataset", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("info", help="print the card and label statistics").add_argument("path")
    show_p = sub.add_parser("show", help="write a picture strip and label histograms")
    show_p.add_argument("path")
    show_p.add_argument("--out", required=True, help="folder for strip.png and histograms.png")
    show_p.add_argument("--count", type=int, default=8, help="frames in the strip")
    merge_p = sub.add_parser("merge", help="merge shard folders into one dataset")
    merge_p.add_argument("out")
    merge_p.add_argument("sources", nargs="+")
    args = parser.parse_args(argv)
    try:
        if args.command == "info":
            info(args.path)
        elif args.command == "show":
            for file in show(args.path, args.out, args.count):
                print(file)
        else:
            card = merge(args.out, args.sources)
            print(f"{args.out}: {card['episodes']} episodes, {card['frames']} frames")
    except store.DatasetError as err:
        sys.exit(f"mtlfd-dataset: {err}")


if __name__ == "__main__":
    main()
