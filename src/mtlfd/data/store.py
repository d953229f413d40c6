"""The zarr v3 demonstration store: an atomic episode writer, a checked reader and the dataset card.

Layout (a local folder)::

    PATH/zarr.json              zarr root group
    PATH/card.json              dataset card: schema version, how it was made, counts, label stats
    PATH/episodes/ep_000042/    one zarr group per COMPLETE episode (arrays of schema.ARRAYS)
    PATH/.partial/              episodes being written; never read, cleaned on the next run

An episode is written under ``.partial/`` and then moved into ``episodes/`` with one ``os.rename``
(atomic on a POSIX filesystem), so a reader or a killed writer never sees half an episode.
Arrays are compressed with blosc-zstd; frames are chunked by :data:`schema.FRAME_CHUNK` frames.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Iterable, Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from mtlfd.data.schema import ARRAYS, SCHEMA_VERSION, ArraySpec, episode_index, episode_name, validate_episode
from mtlfd.names import AFFORDANCES, COMMANDS, PRIMITIVES

CARD = "card.json"
EPISODES = "episodes"
PARTIAL = ".partial"
#: Frames: one blosc block per chunk (blocksize >= 8 frames), so zstd sees the redundancy *between*
#: consecutive frames: 25x smaller than raw on the 320x180 camera (default-town dataset,
#: benchmarks/results/data_pipeline.md) vs 8.5x with blosc's default small blocks and bit-shuffle
#: (shuffling does nothing for uint8 anyway).
_FRAME_COMPRESSOR = BloscCodec(cname="zstd", clevel=5, shuffle="noshuffle", blocksize=1 << 23)
_STEP_COMPRESSOR = BloscCodec(cname="zstd", clevel=5, shuffle="bitshuffle")
#: Card keys that identify how a dataset is made; a run that disagrees must use another path.
IDENTITY_KEYS: tuple[str, ...] = ("schema_version", "sim", "base_seed", "annotators", "max_frames")
#: Card keys recomputed from the episodes (the rest say how the dataset was made).
SUMMARY_KEYS: tuple[str, ...] = (
    "schema_version", "created", "updated", "episodes", "frames", "seeds", "frames_per_episode",
    "done_reasons", "label_stats", "finished", "verified",
)  # fmt: skip


class DatasetError(RuntimeError):
    """A dataset that cannot be read (missing, empty, corrupt, wrong version); the message names the file."""


class NonFiniteError(DatasetError, ValueError):
    """A NaN or infinite value in an episode's arrays; the message names the episode, array and frame."""


def non_finite_frames(values: np.ndarray) -> np.ndarray:
    """Indices (along the first, time axis) of the frames of ``values`` holding a NaN or an infinity.

    Integer and boolean arrays are finite by construction, so only float arrays are scanned.
    """
    values = np.asarray(values)
    if values.dtype.kind not in "fc" or values.size == 0:
        return np.zeros(0, np.int64)
    bad = ~np.isfinite(values.reshape(len(values), -1) if values.ndim > 1 else values[:, None])
    return np.flatnonzero(bad.any(axis=1))


def describe_frames(frames: np.ndarray, limit: int = 5) -> str:
    """``"frame 17"`` / ``"frames 3, 4, 9 (+12 more)"`` for a message."""
    shown = ", ".join(str(int(f)) for f in frames[:limit])
    more = f" (+{len(frames) - limit} more)" if len(frames) > limit else ""
    return f"frame{'s' if len(frames) > 1 else ''} {shown}{more}"


def check_finite(arrays: Mapping[str, np.ndarray], where: str) -> None:
    """Raises :class:`NonFiniteError` naming ``where``, the array and the frames of any NaN / infinity."""
    for key, values in arrays.items():
        frames = non_finite_frames(values)
        if len(frames):
            first = np.asarray(values)[frames[0]]
            value = first if np.ndim(first) == 0 else first[~np.isfinite(first)].flat[0]
            raise NonFiniteError(
                f"{where}: array '{key}' holds a non-finite value ({value}) at {describe_frames(frames)}"
            )


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _write_json_atomic(path: Path, payload: Mapping[str, Any]) -> None:
    """Writes JSON to a temp file then replaces ``path``: readers see the old or the new card, never half."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True))
    os.replace(tmp, path)


def read_card(root: str | Path) -> dict[str, Any]:
    """Reads and checks ``root/card.json``.

    Raises:
        DatasetError: if the folder or card is missing, the card is not JSON, or its schema version differs.
    """
    root = Path(root)
    path = root / CARD
    if not root.is_dir():
        raise DatasetError(f"no dataset at {root}: the folder does not exist (make it with mtlfd-generate)")
    if not path.is_file():
        raise DatasetError(f"{path} is missing: {root} is not an mtlfd dataset (or its creation was cut off)")
    try:
        card = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path} is not valid JSON ({err}); the card is corrupt") from err
    version = card.get("schema_version") if isinstance(card, dict) else None
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"{path} has schema version {version!r} but this mtlfd reads version {SCHEMA_VERSION}; "
            "regenerate the dataset"
        )
    return card


def create_store(root: str | Path, identity: Mapping[str, Any]) -> dict[str, Any]:
    """Creates an empty dataset at ``root``, or reopens one made with the same ``identity``.

    Args:
        root: dataset folder.
        identity: how the data is made (``sim`` config, ``base_seed``, ``annotators``, ``max_frames``,
            frame rate, ...); written into the card on creation.

    Returns:
        The card.

    Raises:
        DatasetError: if ``root`` holds a dataset made differently (mixing them would corrupt statistics
            and seeds), or a non-dataset folder with files in it.
    """
    root = Path(root)
    identity = {"schema_version": SCHEMA_VERSION, **identity}
    if (root / CARD).is_file():
        card = read_card(root)
        diff = [k for k in IDENTITY_KEYS if k in identity and card.get(k) != identity[k]]
        if diff:
            raise DatasetError(
                f"{root / CARD} was made with different {', '.join(diff)}; write to a new path or delete it"
            )
        return card
    if root.is_dir() and any(root.iterdir()) and not (root / "zarr.json").is_file():
        raise DatasetError(f"{root} exists and is not an mtlfd dataset; pick an empty or new folder")
    group = zarr.open_group(root, mode="a")
    group.require_group(EPISODES)
    (root / PARTIAL).mkdir(exist_ok=True)
    card = {**identity, "created": _now(), "episodes": 0, "frames": 0}
    _write_json_atomic(root / CARD, card)
    return card


def complete_episodes(root: str | Path) -> dict[int, Path]:
    """Index -> folder of every complete episode (only those moved into ``episodes/``)."""
    folder = Path(root) / EPISODES
    found: dict[int, Path] = {}
    if folder.is_dir():
        for entry in folder.iterdir():
            index = episode_index(entry.name)
            if index is not None and (entry / "zarr.json").is_file():
                found[index] = entry
    return dict(sorted(found.items()))


def discard_partials(root: str | Path, shard: int = 0, num_shards: int = 1) -> list[str]:
    """Deletes the half-written episodes of one shard (index % num_shards == shard); returns their names.

    A shard cleans only its own indices, so machines writing other shards into the same folder keep
    their in-progress episodes.
    """
    folder = Path(root) / PARTIAL
    removed = []
    for entry in folder.iterdir() if folder.is_dir() else ():
        index = episode_index(entry.name.split(".")[0])
        if index is None or index % num_shards == shard:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry.name)
    return removed


def write_episode(
    root: str | Path, index: int, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]
) -> Path:
    """Writes one complete episode, visible to readers only once every chunk is on disk.

    Args:
        root: dataset folder made by :func:`create_store`.
        index: episode index (its seed is ``base_seed + index``).
        arrays: every array of :data:`schema.ARRAYS`, time first (extra arrays, e.g. a user
            annotator's output, are stored too, chunked like the small per-step arrays).
        attrs: JSON-able episode metadata (seed, done reason, label counts).

    Returns:
        The episode folder.

    Raises:
        ValueError: if ``arrays`` do not match the schema (checked before anything is written).
        NonFiniteError: if any float array holds a NaN or an infinity (a label the network would
            silently learn from), naming the episode, the array and the frames; nothing is written.
    """
    root = Path(root)
    length = validate_episode(arrays)
    name = episode_name(index)
    seed = f", seed {attrs['seed']}" if "seed" in attrs else ""
    check_finite(arrays, f"refusing to write episode {name}{seed} to {root}")
    final = root / EPISODES / name
    tmp = root / PARTIAL / f"{name}.{uuid.uuid4().hex[:8]}"
    group = zarr.open_group(tmp, mode="w", attributes={**attrs, "frames": length})
    for key, values in arrays.items():
        spec = ARRAYS.get(key, ArraySpec(np.asarray(values).dtype.str, ()))  # user annotator outputs
        data = np.ascontiguousarray(values, dtype=spec.dtype)
        out = group.create_array(
            key,
            shape=data.shape,
            dtype=data.dtype,
            chunks=spec.chunks(data.shape),
            compressors=_FRAME_COMPRESSOR if spec.image else _STEP_COMPRESSOR,
            # Empty chunks are written too, so a missing chunk file always means damage.
            config={"write_empty_chunks": True},
        )
        out[...] = data
    try:
        os.rename(tmp, final)
    except OSError:  # another writer finished the same episode first: keep theirs
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def _expected_chunks(array: zarr.Array) -> list[Path]:
    grid = [range(-(-s // c)) for s, c in zip(array.shape, array.chunks, strict=True)]
    return [Path("c", *map(str, idx)) for idx in np.ndindex(*[len(g) for g in grid])]


def read_array(folder: Path, key: str, selection: slice | tuple = slice(None)) -> np.ndarray:
    """Reads ``folder/key`` (or a time ``selection`` of it), checking that no chunk is missing or corrupt.

    Raises:
        DatasetError: naming the array or the damaged chunk file.
    """
    where = folder / key
    try:
        array = zarr.open_array(where, mode="r")
    except Exception as err:  # zarr raises several types for unreadable metadata
        raise DatasetError(f"{where}: array metadata is missing or corrupt ({err})") from err
    missing = [c for c in _expected_chunks(array) if not (where / c).is_file()]
    if missing:
        raise DatasetError(f"{where / missing[0]}: chunk file is missing (truncated episode)")
    try:
        return np.asarray(array[selection])
    except Exception as err:
        raise DatasetError(f"{_find_bad_chunk(array, where)}: chunk is corrupt or truncated ({err})") from err


def _find_bad_chunk(array: zarr.Array, where: Path) -> Path:
    """The first chunk file of ``array`` that fails to decode (``where`` if none does alone)."""
    for chunk in _expected_chunks(array):
        block = tuple(int(i) for i in chunk.parts[1:])
        try:
            array.get_block_selection(block)
        except Exception:
            return where / chunk
    return where


class DemoStore:
    """Read access to a dataset folder: the card, the complete episodes and their arrays.

    Args:
        root: dataset folder.

    Raises:
        DatasetError: if the dataset is missing, has another schema version, or holds no complete episode.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.card = read_card(self.root)
        self.episodes = complete_episodes(self.root)
        if not self.episodes:
            raise DatasetError(
                f"{self.root / EPISODES} holds no complete episode; run mtlfd-generate to fill it"
            )

    def attrs(self, index: int) -> dict[str, Any]:
        """Metadata of episode ``index`` (seed, frames, done reason, label counts)."""
        path = self.episodes[index] / "zarr.json"
        try:
            return dict(json.loads(path.read_text()).get("attributes", {}))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise DatasetError(f"{path} is corrupt ({err})") from err

    def lengths(self) -> dict[int, int]:
        """Frames per complete episode."""
        return {i: int(self.attrs(i)["frames"]) for i in self.episodes}

    def read(self, index: int, key: str, selection: slice | tuple = slice(None)) -> np.ndarray:
        """One array (or a time slice) of episode ``index``."""
        return read_array(self.episodes[index], key, selection)

    def image_shape(self) -> tuple[int, int]:
        """(height, width) of the front camera frames, in pixels."""
        first = next(iter(self.episodes.values()))
        shape = zarr.open_array(first / "rgb", mode="r").shape
        return int(shape[1]), int(shape[2])

    def load(self, keys: Iterable[str]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Decodes ``keys`` of every episode into memory, concatenated along time.

        Returns:
            ``(arrays, starts)``: arrays with all episodes back to back, and the (E+1,) frame offsets
            of the episodes in that order (episode ``e`` spans ``starts[e]:starts[e+1]``).
        """
        keys = list(keys)
        first = next(iter(self.episodes.values()))
        unknown = [k for k in keys if not (first / k / "zarr.json").is_file()]
        if unknown:
            raise DatasetError(f"{first} has no arrays {unknown}; valid: {', '.join(ARRAYS)}")
        lengths = self.lengths()
        starts = np.concatenate([[0], np.cumsum(list(lengths.values()))]).astype(np.int64)
        out = {}
        for key in keys:
            parts = [self.read(i, key) for i in self.episodes]
            out[key] = np.concatenate(parts) if len(parts) > 1 else parts[0]
        return out, starts


def label_statistics(store: DemoStore) -> dict[str, Any]:
    """Frame counts and label frequencies over the whole dataset (written into the card, shown by ``info``).

    A "pedestrian near" frame has an approaching or departing pedestrian within 20 m ahead; "in the
    opposite lane" means ``opposite_lane_fraction`` > 0.1 (an overtake or a wide turn).
    """
    arrays, _ = store.load(["affordances", "affordance_mask", "primitives", "noise", "speed", "command"])
    aff, mask = arrays["affordances"], arrays["affordance_mask"]
    col = {name: i for i, name in enumerate(AFFORDANCES)}
    frames = len(aff)
    ped_lon = [col["ped_approaching_lon"], col["ped_departing_lon"]]
    ped_near = (mask[:, ped_lon] & (np.abs(aff[:, ped_lon]) < 20.0)).any(axis=1)
    return {
        "frames": frames,
        "vehicle_ahead": float(mask[:, col["lead_distance"]].mean()),
        "oncoming_vehicle": float(mask[:, col["oncoming_distance"]].mean()),
        "pedestrian_near": float(ped_near.mean()),
        "opposite_lane": float((aff[:, col["opposite_lane_fraction"]] > 0.1).mean()),
        "sidewalk": float((aff[:, col["sidewalk_fraction"]] > 0.1).mean()),
        "noise": float(arrays["noise"].mean()),
        "stopped": float((arrays["speed"] < 0.5).mean()),
        "mean_speed_ms": float(arrays["speed"].mean()),
        "primitives": {p: float(arrays["primitives"][:, i].mean()) for i, p in enumerate(PRIMITIVES)},
        "commands": np.bincount(arrays["command"].astype(np.int64), minlength=4).tolist(),
    }


def update_card(root: str | Path, **fields: Any) -> dict[str, Any]:
    """Sets ``fields`` in the card (atomically) and returns it."""
    card = {**read_card(root), **fields}
    _write_json_atomic(Path(root) / CARD, card)
    return card


def refresh_card(root: str | Path) -> dict[str, Any]:
    """Recomputes the card's counts and label statistics from the complete episodes on disk.

    Called at the end of every generation run (and by ``mtlfd-dataset merge``); the episodes are the
    truth, the card a summary of them, so a card left stale by a killed run is repaired here.
    """
    root = Path(root)
    card = read_card(root)
    episodes = complete_episodes(root)
    card.update(episodes=len(episodes), frames=0, updated=_now())
    if episodes:
        store = DemoStore(root)
        lengths = store.lengths()
        card.update(
            frames=int(sum(lengths.values())),
            seeds=[int(store.attrs(i)["seed"]) for i in store.episodes],
            frames_per_episode={"min": min(lengths.values()), "max": max(lengths.values())},
            done_reasons=_count(store.attrs(i).get("done_reason", "") for i in store.episodes),
            sources=source_counts(store),
            label_stats=label_statistics(store),
        )
    _write_json_atomic(root / CARD, card)
    return card


def source_counts(store: DemoStore) -> dict[str, dict[str, int]]:
    """Episodes and frames per source: ``expert`` demonstrations, ``dagger/<iteration>`` rollouts, ...

    An episode's ``source`` (and ``iteration``) attributes say who drove it; demonstrations made before
    sources were recorded count as ``expert``.
    """
    out: dict[str, dict[str, int]] = {}
    for index in store.episodes:
        attrs = store.attrs(index)
        source = str(attrs.get("source", "expert"))
        key = f"{source}/{attrs['iteration']}" if "iteration" in attrs else source
        row = out.setdefault(key, {"episodes": 0, "frames": 0})
        row["episodes"] += 1
        row["frames"] += int(attrs["frames"])
    return dict(sorted(out.items()))


def _count(values: Iterable[str]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for value in values:
        counts[value or "max_frames"] = counts.get(value or "max_frames", 0) + 1
    return counts


#: Allowed values of the arrays that have a range: array -> ((column or None, low, high, what), ...).
#: ``mtlfd-dataset verify`` reports every frame outside them.
VALUE_RANGES: dict[str, tuple[tuple[int | None, float, float, str], ...]] = {
    "controls": ((0, -1.0, 1.0, "steer"), (1, 0.0, 1.0, "throttle"), (2, 0.0, 1.0, "brake")),
    "executed": ((0, -1.0, 1.0, "steer"), (1, 0.0, 1.0, "throttle"), (2, 0.0, 1.0, "brake")),
    "speed": ((None, 0.0, np.inf, "speed (m/s)"),),
    "command": ((None, 0, len(COMMANDS) - 1, "command index"),),
    "time": ((None, 0.0, np.inf, "time (s)"),),
    "affordances": tuple(
        (i, 0.0, 1.0, name) for i, name in enumerate(AFFORDANCES) if name.endswith("_fraction")
    ),
    "agents": ((0, 0, 2, "agent kind"),),
}


def _value_problems(key: str, data: np.ndarray) -> list[str]:
    """Non-finite values and values outside :data:`VALUE_RANGES` of one decoded array."""
    problems = []
    bad = non_finite_frames(data)
    if len(bad):
        problems.append(f"non-finite values at {describe_frames(bad)}")
    for column, low, high, what in VALUE_RANGES.get(key, ()):
        values = data if column is None else data[..., column]
        with np.errstate(invalid="ignore"):
            outside = (values < low) | (values > high)
        frames = np.flatnonzero(outside.reshape(len(values), -1).any(axis=1))
        if len(frames):
            example = values[frames[0]].flat[np.flatnonzero(outside[frames[0]])[0] if values.ndim > 1 else 0]
            problems.append(f"{what} outside [{low}, {high}] at {describe_frames(frames)} (e.g. {example})")
    return problems


def _episode_frames(folder: Path) -> int | None:
    """The frame count in an episode's metadata, ``None`` when that is unreadable."""
    try:
        return int(json.loads((folder / "zarr.json").read_text())["attributes"]["frames"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def verify_episode(folder: Path, camera: Mapping[str, Any] | None = None) -> list[str]:
    """Every problem of one episode folder, each as ``"<file>: <what is wrong>"`` (empty when sound).

    Decodes every chunk of every array and checks the dtype and shape against :data:`ARRAYS`, the
    frame count against the episode's metadata, the camera size against the card's ``camera``
    (``{"width", "height"}``), and the values for finiteness and :data:`VALUE_RANGES`.
    """
    problems: list[str] = []
    frames = _episode_frames(folder)
    if frames is None:
        problems.append(f"{folder / 'zarr.json'}: episode metadata is unreadable or has no frame count")
    present = sorted(p.name for p in folder.iterdir() if (p / "zarr.json").is_file())
    for key in [*ARRAYS, *(k for k in present if k not in ARRAYS)]:
        where = folder / key
        if key not in present:
            problems.append(f"{where}: array is missing")
            continue
        try:
            array = zarr.open_array(where, mode="r")
        except Exception as err:  # zarr raises several types for unreadable metadata
            problems.append(f"{where / 'zarr.json'}: array metadata is corrupt ({err})")
            continue
        spec = ARRAYS.get(key)
        shape = tuple(array.shape)
        if spec is not None:
            if np.dtype(array.dtype) != np.dtype(spec.dtype):
                problems.append(f"{where}: dtype {array.dtype}, the schema says {spec.dtype}")
            tail_ok = len(shape) == 1 + len(spec.tail) and all(
                w is None or w == g for w, g in zip(spec.tail, shape[1:], strict=True)
            )
            if not tail_ok:
                problems.append(
                    f"{where}: shape {shape}, the schema says (T, {', '.join(map(str, spec.tail))})"
                )
        if frames is not None and shape and shape[0] != frames:
            problems.append(f"{where}: {shape[0]} frames, the episode metadata says {frames}")
        if key == "rgb" and camera and len(shape) == 4:
            want = (int(camera.get("height", shape[1])), int(camera.get("width", shape[2])))
            if shape[1:3] != want:
                problems.append(
                    f"{where}: frames are {shape[1]}x{shape[2]}, the card's camera is {want[0]}x{want[1]}"
                )
        blocks, damaged = [], False
        for chunk in _expected_chunks(array):
            if not (where / chunk).is_file():
                problems.append(f"{where / chunk}: chunk file is missing")
                damaged = True
                continue
            try:
                block = array.get_block_selection(tuple(int(i) for i in chunk.parts[1:]))
            except Exception as err:
                problems.append(f"{where / chunk}: chunk is corrupt or truncated ({type(err).__name__})")
                damaged = True
                continue
            if not (spec and spec.image):
                blocks.append(np.asarray(block))
        if blocks and not damaged and shape and shape[0] > 0:
            problems.extend(f"{where}: {p}" for p in _value_problems(key, np.concatenate(blocks)))
    return problems


def verify(root: str | Path) -> tuple[dict[str, Any], list[str]]:
    """Checks a whole dataset: the card, every complete episode (:func:`verify_episode`), the counts.

    Returns:
        ``(summary, problems)``: episodes and frames found, and every problem as
        ``"<file>: <what is wrong>"`` (empty when the dataset is sound).

    Raises:
        DatasetError: when ``root`` is not a readable dataset at all (no folder, no card, other version).
    """
    root = Path(root)
    card = read_card(root)
    episodes = complete_episodes(root)
    problems: list[str] = []
    if not episodes:
        problems.append(f"{root / EPISODES}: holds no complete episode")
    camera = dict(((card.get("sim") or {}).get("sensors") or {}).get("rgb") or {})
    frames = 0
    for folder in episodes.values():
        problems.extend(verify_episode(folder, camera))
        frames += _episode_frames(folder) or 0
    if card.get("episodes") not in (None, len(episodes)):
        problems.append(f"{root / CARD}: says {card['episodes']} episodes, {len(episodes)} are on disk")
    return {"episodes": len(episodes), "frames": frames}, problems


def record_verification(root: str | Path, problems: list[str]) -> dict[str, Any]:
    """Notes in the card when and with what outcome the dataset was verified (``info`` shows it).

    The note carries a fingerprint of the episodes (:func:`episodes_fingerprint`): an episode added,
    replaced or removed later changes it, so ``info`` can tell that the verification is out of date.
    """
    note = {
        "at": _now(),
        "ok": not problems,
        "problems": len(problems),
        "episodes": episodes_fingerprint(root),
    }
    return update_card(root, verified=note)


def episodes_fingerprint(root: str | Path) -> str:
    """A digest of the complete episodes' names and metadata times (changes when any is rewritten)."""
    import hashlib

    digest = hashlib.sha1()
    for folder in complete_episodes(root).values():
        digest.update(f"{folder.name}:{(folder / 'zarr.json').stat().st_mtime_ns};".encode())
    return digest.hexdigest()


def verification_status(root: str | Path, card: Mapping[str, Any] | None = None) -> str:
    """One line for ``info``: verified and when, failed, out of date, or never verified."""
    note = (card if card is not None else read_card(root)).get("verified")
    if not isinstance(note, Mapping):
        return "not verified (run mtlfd-dataset verify PATH)"
    if note.get("episodes") != episodes_fingerprint(root):
        return (
            f"not verified since the last change (verified {note.get('at')}; run mtlfd-dataset verify PATH)"
        )
    if not note.get("ok"):
        return f"FAILED at {note.get('at')}: {note.get('problems')} problems (run mtlfd-dataset verify PATH)"
    return f"verified at {note.get('at')} (every chunk decodes; values finite, in range)"
