"""Run exported policies: onnxruntime for ONNX artifacts, ``torch.jit`` for TorchScript ones.

:class:`ExportedModel` is the artifact as a function of numpy arrays (what a non-mtlfd consumer
does, in a dozen lines); :class:`ExportedPolicy` puts it behind the :class:`mtlfd.eval.policy.Policy` API,
so ``mtlfd-evaluate export=<folder>`` and the overlays drive it like a checkpoint. This module also
names the artifact's interface (:data:`INPUTS`, output names) that :mod:`mtlfd.deploy.export` writes.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtlfd.data.spec import DataSpec
from mtlfd.eval.policy import CheckpointError, Policy
from mtlfd.registries import POLICY_RUNTIMES

#: The inputs of every exported graph, in call order.
INPUTS: tuple[str, ...] = ("frames", "speed", "command")


class ExportError(CheckpointError):
    """An export artifact is missing, unreadable, or given inputs it was not exported for."""


def spec_path(path: str | Path) -> Path:
    """The ``spec.json`` of an artifact given as its folder, its spec or its model file.

    Raises:
        ExportError: when no spec.json is there.
    """
    path = Path(path)
    spec = path / "spec.json" if path.is_dir() else path.with_name("spec.json")
    if not path.exists():
        raise ExportError(f"export {path} does not exist; make one with mtlfd-export checkpoint=...")
    if not spec.is_file():
        raise ExportError(f"export {path} has no spec.json beside it; it was not written by mtlfd-export")
    return spec


def flat_name(key: str) -> str:
    """The graph output name of a network output key: the key, or ``predicted_<key>`` where the key is
    also an input name (the speed head's ``speed``), since a graph cannot name two values alike."""
    return f"predicted_{key}" if key in INPUTS else key


def network_key(name: str) -> str:
    """The network output key of a graph output name (inverse of :func:`flat_name`)."""
    key = name.removeprefix("predicted_")
    return key if key in INPUTS else name


def read_spec(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The ``spec.json`` of an artifact (folder, spec or model file) and its parsed contents.

    Raises:
        ExportError: no spec.json there, or one that is not JSON.
    """
    spec_file = spec_path(path)
    try:
        return spec_file, json.loads(spec_file.read_text())
    except json.JSONDecodeError as exc:
        raise ExportError(f"export spec {spec_file} is unreadable ({exc!r})") from None


def nest_outputs(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Flat graph outputs -> the network's output dict (``attention`` nested, ``predicted_speed`` back
    to ``speed``), as :meth:`mtlfd.models.MTLfDNet.forward` returns it."""
    nested: dict[str, Any] = {network_key(k): v for k, v in flat.items() if not k.startswith("attention.")}
    nested["attention"] = {k.split(".", 1)[1]: v for k, v in flat.items() if k.startswith("attention.")}
    return nested


class ExportedModel:
    """An exported artifact as a function ``run(frames, speed, command) -> {output name: array}``.

    Args:
        path: the artifact folder, its ``spec.json`` or its model file.
        device: ``cpu`` or ``cuda[:i]``.
        threads: intra-op threads of onnxruntime (default: torch's current setting, so evaluation
            workers that pin torch to one thread pin onnxruntime too).

    Raises:
        ExportError: a missing or unreadable artifact.
    """

    def __init__(self, path: str | Path, device: str = "cpu", threads: int | None = None) -> None:
        spec_file, self.spec = read_spec(path)
        try:
            fmt, model_file = self.spec["format"], spec_file.parent / self.spec["model_file"]
        except KeyError as exc:
            raise ExportError(f"export spec {spec_file} is unreadable ({exc!r})") from None
        if not model_file.is_file():
            raise ExportError(f"export {spec_file.parent} lacks its model file {model_file.name}")
        self.name = str(spec_file.parent)
        #: What the exported network was trained on (the spec's ``data_spec`` fields).
        self.data_spec = DataSpec.from_dict(self.spec)
        self.format = fmt
        self.outputs: list[str] = list(self.spec["outputs"])
        self.device = torch.device(device)
        if fmt == "onnx":
            self._session = self._onnx_session(model_file, threads)
        elif fmt == "torchscript":
            self._module = torch.jit.load(str(model_file), map_location=self.device).eval()
        else:
            raise ExportError(f"export {spec_file.parent} has unknown format {fmt!r}")

    def _onnx_session(self, model_file: Path, threads: int | None) -> Any:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads or torch.get_num_threads())
        options.inter_op_num_threads = 1
        providers = ["CPUExecutionProvider"]
        if self.device.type == "cuda":
            if "CUDAExecutionProvider" not in ort.get_available_providers():
                raise ExportError("device=cuda needs onnxruntime-gpu (onnxruntime has no CUDA provider here)")
            providers.insert(0, ("CUDAExecutionProvider", {"device_id": self.device.index or 0}))
        return ort.InferenceSession(str(model_file), options, providers=providers)

    @property
    def history(self) -> int:
        """Frames per input window."""
        return int(self.spec["history"])

    def check_inputs(self, frames: np.ndarray) -> None:
        """Checks one window batch against the exported layout.

        Raises:
            ExportError: naming the expected and the given shape or dtype.
        """
        trained = self.data_spec
        if frames.dtype != np.uint8 or frames.ndim != 5 or frames.shape[-1] != 3:
            layout = f"(B, {trained.history}, {trained.height}, {trained.width}, 3)"
            raise ExportError(
                f"{self.name} takes uint8 frames {layout}, got {frames.dtype} {tuple(frames.shape)}"
            )
        given = DataSpec(history=frames.shape[1], height=frames.shape[2], width=frames.shape[3])
        problem = trained.mismatch(given, self.name, f"the input frames {tuple(frames.shape)}")
        if problem:
            raise ExportError(problem)

    def run(self, frames: np.ndarray, speed: np.ndarray, command: np.ndarray) -> dict[str, np.ndarray]:
        """One forward pass.

        Args:
            frames: uint8 (B, T, H, W, 3), the last T camera images, oldest first.
            speed: (B,) m/s.
            command: (B,) indices into ``names.COMMANDS``.

        Returns:
            ``{name: array}`` for every name of ``spec["outputs"]``, float32.
        """
        self.check_inputs(frames)
        speed = np.asarray(speed, np.float32).reshape(-1)
        command = np.asarray(command, np.int64).reshape(-1)
        if self.format == "onnx":
            values = self._session.run(self.outputs, {"frames": frames, "speed": speed, "command": command})
        else:
            with torch.inference_mode():
                tensors = self._module(
                    torch.from_numpy(np.ascontiguousarray(frames)).to(self.device),
                    torch.from_numpy(speed).to(self.device),
                    torch.from_numpy(command).to(self.device),
                )
            values = [t.float().cpu().numpy() for t in tensors]
        return dict(zip(self.outputs, values, strict=True))


@POLICY_RUNTIMES.register("export")
class ExportedPolicy(Policy):
    """:class:`~mtlfd.eval.policy.Policy` on an :class:`ExportedModel` (built by ``Policy.from_export``).

    It keeps the same rolling window (uint8 frames, the first repeated at an episode start) and
    returns the same output dict in ``last_output`` (numpy arrays instead of tensors). The class is
    eval's ``export`` policy runtime (``POLICY_RUNTIMES``): eval finds it there instead of importing
    deploy, the layer above it.
    """

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> ExportedPolicy:
        """The policy of the artifact at ``path`` (folder, spec.json or model file) on ``device``.

        Raises:
            ExportError: a missing or unreadable artifact.
        """
        return cls(ExportedModel(path, device=device))

    @staticmethod
    def read_data_spec(path: str | Path) -> DataSpec:
        """What the artifact was trained on, read from its spec.json without loading the model.

        Raises:
            ExportError: a missing or unreadable spec.json.
        """
        return DataSpec.from_dict(read_spec(path)[1])

    def __init__(self, model: ExportedModel) -> None:
        self.model = model
        self.device = model.device
        self.precision = "32"
        self.model_cfg = dict(model.spec.get("model") or {})
        self._bind_spec(model.data_spec, model.name, model.history)
        self._frames: deque[np.ndarray] = deque(maxlen=self.history)

    def _window(self, rgb: np.ndarray) -> np.ndarray:
        """Pushes the current frame and returns the uint8 (1, T, H, W, 3) window, oldest first."""
        frame = np.ascontiguousarray(rgb, np.uint8)
        if not self._frames:
            self._frames.extend([frame] * self.history)
        else:
            self._frames.append(frame)
        return np.stack(self._frames)[None]

    def forward(
        self, obs: Mapping[str, Any], aux_override: Mapping[str, Any] | None = None
    ) -> dict[str, Any]:
        """Pushes the observation into the history and runs the artifact; returns the output dict.

        Raises:
            ValueError: for an ``aux_override``: an export has no input for the control path.
        """
        if aux_override:
            raise ValueError("an exported policy has no auxiliary input: interventions need checkpoint=PATH")
        flat = self.model.run(
            self._window(obs["rgb"]),
            np.asarray(obs["speed"], np.float32).reshape(1),
            np.asarray(obs["command"], np.int64).reshape(1),
        )
        return nest_outputs(flat)
