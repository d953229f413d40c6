"""The simulator's configuration: one validated, frozen value built from a plain mapping (or Hydra node).

Everything is checked in :meth:`SimConfig.from_mapping` before any simulation starts, so a bad
config fails with one sentence (negative counts, a town too small for its vehicles, unknown sensor or
expert names, a field of view outside (0, 180) degrees, unknown keys).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from mtlfd.plain import to_plain
from mtlfd.registries import EXPERTS, SENSORS, TOWNS
from mtlfd.sim.noise import NoiseParams
from mtlfd.sim.pedestrians import PedestrianParams, SidewalkGraph, build_sidewalk_graph
from mtlfd.sim.signals import LightParams
from mtlfd.sim.town import Town
from mtlfd.sim.traffic import TrafficParams

DEFAULT_TOWN: dict[str, Any] = {"type": "grid", "seed": 0, "nx": 5, "ny": 4, "block_length": 140.0}
DEFAULT_SENSORS: dict[str, Any] = {
    "rgb": {"type": "front_camera", "width": 320, "height": 180, "fov_deg": 100.0},
    "bev": {"type": "bev", "size": 128, "metres": 40.0},
}


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated episode except its seed.

    Attributes:
        town: ``TOWNS`` config (``type`` + builder kwargs).
        n_vehicles: NPC vehicles (paper: 120).
        n_pedestrians: pedestrians (paper: 140).
        sim_hz: physics sub-steps per second; record_hz: recorded frames (and expert decisions) per second.
        max_time_s: episode time limit (truncation).
        stuck_s: seconds the ego may stand still before the episode ends as ``stuck``.
        n_goals: random goal lanes the route visits.
        command_distance_m: a turn command is issued this many metres before a junction.
        lights, traffic, pedestrians, noise: component parameters.
        expert: ``EXPERTS`` config; sensors: name -> ``SENSORS`` config (``rgb`` is the observation).
        render: False skips the cameras (fast label-only runs and statistics).
    """

    town: Mapping[str, Any] = field(default_factory=lambda: dict(DEFAULT_TOWN))
    n_vehicles: int = 120
    n_pedestrians: int = 140
    sim_hz: float = 12.0
    record_hz: float = 6.0
    max_time_s: float = 480.0
    stuck_s: float = 90.0
    n_goals: int = 1
    command_distance_m: float = 20.0
    lights: LightParams = field(default_factory=LightParams)
    traffic: TrafficParams = field(default_factory=TrafficParams)
    pedestrians: PedestrianParams = field(default_factory=PedestrianParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    expert: Mapping[str, Any] = field(default_factory=lambda: {"type": "rule_based"})
    sensors: Mapping[str, Mapping[str, Any]] = field(default_factory=lambda: dict(DEFAULT_SENSORS))
    render: bool = True

    @property
    def substeps(self) -> int:
        """Physics sub-steps per recorded frame."""
        return round(self.sim_hz / self.record_hz)

    @staticmethod
    def from_mapping(cfg: Mapping[str, Any] | None = None) -> SimConfig:
        """Builds and validates a config from a (possibly nested, possibly OmegaConf) mapping.

        Raises:
            ValueError: with one sentence naming the first problem found.
        """
        raw = to_plain(cfg or {})
        fields = {f.name for f in dataclasses.fields(SimConfig)}
        unknown = set(raw) - fields
        if unknown:
            raise ValueError(f"unknown sim config keys {sorted(unknown)}; valid keys: {sorted(fields)}")
        nested = {
            "lights": LightParams,
            "traffic": TrafficParams,
            "pedestrians": PedestrianParams,
            "noise": NoiseParams,
        }
        kwargs = dict(raw)
        for key, cls in nested.items():
            if key in kwargs:
                kwargs[key] = _dataclass_from(cls, kwargs[key], key)
        if "sensors" in kwargs:
            kwargs["sensors"] = {**DEFAULT_SENSORS, **kwargs["sensors"]}
        config = SimConfig(**kwargs)
        config.validate()
        return config

    def validate(self) -> None:
        """Raises ValueError on the first inconsistent setting (see the module docstring)."""
        from mtlfd.plugins import load_builtins

        load_builtins("sim")
        for name in ("n_vehicles", "n_pedestrians", "n_goals"):
            if int(getattr(self, name)) < (1 if name == "n_goals" else 0):
                raise ValueError(
                    f"{name} must be {'>= 1' if name == 'n_goals' else 'non-negative'}, "
                    f"got {getattr(self, name)}"
                )
        if self.sim_hz <= 0 or self.record_hz <= 0 or self.sim_hz < self.record_hz:
            raise ValueError(
                f"need sim_hz >= record_hz > 0, got sim_hz={self.sim_hz}, record_hz={self.record_hz}"
            )
        if abs(self.sim_hz / self.record_hz - self.substeps) > 1e-6:
            raise ValueError(
                f"sim_hz ({self.sim_hz}) must be a whole multiple of record_hz ({self.record_hz})"
            )
        self.lights.validate()
        self.traffic.validate()
        if self.max_time_s <= 0 or self.stuck_s <= 0:
            raise ValueError("max_time_s and stuck_s must be positive")
        if self.town.get("type") not in TOWNS:
            raise ValueError(
                f"unknown town '{self.town.get('type')}'; valid names: {', '.join(TOWNS.names())}"
            )
        if int(self.town.get("lanes", 1)) > 2:
            # the middle lane of a T junction's stem would have no movement (left leaves from the
            # inner lane, right from the outer one, and there is no straight on)
            raise ValueError(
                f"town.lanes={self.town['lanes']} is not supported: use 1 or 2 lanes per direction "
                "(with 3 or more, a middle lane at a T junction has no turn to take)"
            )
        if self.expert.get("type") not in EXPERTS:
            raise ValueError(
                f"unknown expert '{self.expert.get('type')}'; valid names: {', '.join(EXPERTS.names())}"
            )
        EXPERTS.check(self.expert)  # its options, before any episode builds it
        if "rgb" not in self.sensors:
            raise ValueError("sensors must include 'rgb' (the front camera observation)")
        for key, sensor in self.sensors.items():
            if sensor.get("type") not in SENSORS:
                raise ValueError(
                    f"unknown sensor '{sensor.get('type')}' for '{key}'; "
                    f"valid names: {', '.join(SENSORS.names())}"
                )
            SENSORS.check(sensor)
            fov = sensor.get("fov_deg")
            if fov is not None and not 0.0 < float(fov) < 180.0:
                raise ValueError(f"sensors.{key}.fov_deg must be in (0, 180) degrees, got {fov}")
        town = get_town(self.town)
        capacity = town.vehicle_capacity
        if self.n_vehicles > capacity:
            raise ValueError(
                f"the town has room for about {capacity} vehicles, {self.n_vehicles} requested; "
                "use a larger town (town.nx, town.ny, town.block_length) or fewer vehicles"
            )


def _dataclass_from(cls: type, values: Any, key: str) -> Any:
    """Builds parameter dataclass ``cls`` from a mapping (lists become tuples)."""
    if dataclasses.is_dataclass(values):
        return values
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown:
        raise ValueError(f"unknown {key} keys {sorted(unknown)}; valid keys: {sorted(names)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def _freeze(value: Any) -> Any:
    """A hashable version of a nested config (for caching towns)."""
    if isinstance(value, Mapping):
        return tuple(sorted((k, _freeze(v)) for k, v in value.items()))
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def get_town(town_cfg: Mapping[str, Any]) -> Town:
    """Builds (once per process, then cached) the town described by ``town_cfg``."""
    return _cached_town(_freeze(town_cfg))


@functools.lru_cache(maxsize=8)
def _cached_town(frozen: tuple) -> Town:
    return TOWNS.build(dict(frozen))


def get_sidewalks(town_cfg: Mapping[str, Any]) -> SidewalkGraph:
    """The (cached) sidewalk graph of the town described by ``town_cfg``."""
    return _cached_sidewalks(_freeze(town_cfg))


@functools.lru_cache(maxsize=8)
def _cached_sidewalks(frozen: tuple) -> SidewalkGraph:
    return build_sidewalk_graph(_cached_town(frozen))


def get_raster(town_cfg: Mapping[str, Any]) -> Any:
    """The (cached) semantic :class:`~mtlfd.sim.state.MapRaster` of the town, for the sensors."""
    return _cached_raster(_freeze(town_cfg))


@functools.lru_cache(maxsize=4)
def _cached_raster(frozen: tuple) -> Any:
    from mtlfd.sim.raster import rasterize

    town = _cached_town(frozen)
    return rasterize(town.network, sidewalk_width=town.sidewalk_width)
