"""What a policy was trained on, as one typed value: frames, their size and camera, labels, schema.

A :class:`DataSpec` is read from the dataset when training starts (:meth:`DataSpec.from_dataset`),
written into the checkpoint (``hyper_parameters.data_spec``) and into an export's ``spec.json``
(:meth:`DataSpec.to_dict`), and read back from them (:meth:`DataSpec.from_dict`). Before a policy
drives an env, records rollouts or takes an input batch, :meth:`DataSpec.mismatch` compares what it
was trained on with what it is given (:meth:`DataSpec.from_env`, :meth:`DataSpec.from_camera`): the
one compatibility check, whose answer is one sentence naming the first field that differs.

A field that is ``None`` is unknown (an older checkpoint, an env that says nothing about labels) and
is not compared, so each caller compares exactly what its side knows.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class DataSpec:
    """What the frames and labels of a policy's training data were.

    Attributes:
        history: frames per input window (history + current).
        height: frame height, px.
        width: frame width, px.
        camera: the front camera's sensor config (``sim.sensors.rgb``: ``type``, ``fov_deg``, mount).
        affordances: the affordance columns of the labels, in order (``names.AFFORDANCES`` of the
            dataset's schema).
        schema_version: the dataset schema version (``data.schema.SCHEMA_VERSION`` when recorded).
    """

    history: int | None = None
    height: int | None = None
    width: int | None = None
    camera: Mapping[str, Any] = field(default_factory=dict)
    affordances: tuple[str, ...] | None = None
    schema_version: int | None = None

    @property
    def fov_deg(self) -> float | None:
        """The camera's horizontal field of view, degrees (``None`` when not recorded)."""
        fov = self.camera.get("fov_deg")
        return None if fov is None else float(fov)

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any] | None) -> DataSpec:
        """Reads a checkpoint's ``data_spec`` or an export's ``spec.json`` (missing keys stay unknown)."""
        raw = raw or {}

        def number(key: str) -> int | None:
            return None if raw.get(key) is None else int(raw[key])

        names = raw.get("affordances")
        return cls(
            history=number("history"),
            height=number("height"),
            width=number("width"),
            camera=dict(raw.get("camera") or {}),
            affordances=None if names is None else tuple(str(n) for n in names),
            schema_version=number("schema_version"),
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain containers (checkpoint hyper-parameters, spec.json); unknown fields are left out."""
        raw = {
            "history": self.history,
            "height": self.height,
            "width": self.width,
            "camera": dict(self.camera),
            "affordances": None if self.affordances is None else list(self.affordances),
            "schema_version": self.schema_version,
        }
        return {key: value for key, value in raw.items() if value is not None}

    @classmethod
    def from_dataset(cls, path: str | Path, history: int) -> DataSpec:
        """What a dataset on disk holds, read from its card and its first episode's frame shape.

        Raises:
            DatasetError: not a dataset of this schema (:func:`mtlfd.data.store.read_card`).
        """
        from mtlfd.data.store import DemoStore, read_card
        from mtlfd.names import AFFORDANCES

        card = read_card(path)
        height, width = DemoStore(path).image_shape()
        sensors = (card.get("sim") or {}).get("sensors") or {}
        return cls(
            history=int(history),
            height=int(height),
            width=int(width),
            camera=dict(sensors.get("rgb") or {}),
            affordances=AFFORDANCES,  # a card of this schema version has exactly these columns
            schema_version=int(card["schema_version"]),
        )

    @classmethod
    def from_camera(cls, camera: Mapping[str, Any]) -> DataSpec:
        """The frames a front-camera config (``sim.sensors.rgb``) renders."""
        height, width = camera.get("height"), camera.get("width")
        return cls(
            height=None if height is None else int(height),
            width=None if width is None else int(width),
            camera=dict(camera),
        )

    @classmethod
    def from_env(cls, env: Any) -> DataSpec:
        """The frames an mtlfd gymnasium env gives: the size of its ``rgb`` observation, its camera config."""
        height, width = env.observation_space["rgb"].shape[:2]
        cfg = getattr(env.unwrapped, "cfg", None)
        camera = dict(cfg.sensors.get("rgb") or {}) if cfg is not None else {}
        return cls(height=int(height), width=int(width), camera=camera)

    def mismatch(self, given: DataSpec, name: str, source: str, made: str = "was trained") -> str | None:
        """The first way ``given`` differs from this (training) spec, as one sentence; ``None`` if none.

        Only fields both specs know are compared: frame size, camera type, history, field of view,
        schema version, affordance columns.

        Args:
            given: what the policy is about to be fed.
            name: the policy, as the sentence names it (a checkpoint path, ``dagger.start=...``).
            source: where ``given`` comes from (``the env camera``, ``sim.sensors.rgb``).
            made: how ``name`` came from this spec, as the sentence says it (``was recorded`` for a
                dataset).
        """

        def differ(a: Any, b: Any) -> bool:
            return a is not None and b is not None and a != b

        trained = f"{name} {made}"
        size, given_size = (self.width, self.height), (given.width, given.height)
        if None not in (*size, *given_size) and size != given_size:
            return (
                f"{trained} on {self.width}x{self.height} frames, not the {given.width}x{given.height} of "
                + source
            )
        kind, given_kind = self.camera.get("type"), given.camera.get("type")
        if differ(kind, given_kind):
            return f"{trained} with a {kind} camera, not the {given_kind} of {source}"
        if differ(self.history, given.history):
            return f"{trained} on windows of {self.history} frames, not the {given.history} of {source}"
        if differ(self.fov_deg, given.fov_deg):
            return f"{trained} with a {self.fov_deg} deg camera, not the {given.fov_deg} deg of {source}"
        if differ(self.schema_version, given.schema_version):
            return (
                f"{trained} on dataset schema v{self.schema_version}, not the v{given.schema_version} of "
                + source
            )
        if differ(self.affordances, given.affordances):
            mine, theirs = list(self.affordances or ()), list(given.affordances or ())
            column = next(
                i for i in range(max(len(mine), len(theirs))) if mine[i : i + 1] != theirs[i : i + 1]
            )
            ours, its = ((labels[column : column + 1] or ["nothing"])[0] for labels in (mine, theirs))
            return (
                f"{trained} on {len(mine)} affordances, not the {len(theirs)} of {source} "
                f"(column {column}: {ours} against {its})"
            )
        return None
