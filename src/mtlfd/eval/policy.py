"""Policies that drive the env: a trained network loaded from a checkpoint, or the privileged expert.

Both expose the same two calls, one per env step:

* ``reset(env)`` at the start of an episode (the expert needs the env's privileged world);
* ``act(obs) -> (3,) float32`` (steer, throttle, brake) from the env's observation dict.

:class:`Policy` keeps a rolling buffer of the last ``history`` camera frames (oldest first, the
first frame repeated until the buffer is full, since training windows never start before an
episode) and feeds the network exactly what a training batch holds after transfer: frames
(1, T, 3, H, W) float in [0, 1], speed (1,) m/s, command (1,) int64. The network does its own
normalisation, so there is nothing else to copy from training. ``Policy.from_export`` drives an
exported artifact (ONNX / TorchScript) through the same calls, with the runtime that
:mod:`mtlfd.deploy` registers (eval sits below deploy and never imports it).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtlfd.models import MTLfDNet, build_network
from mtlfd.registry import RegistryError


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or does not fit the environment it is asked to drive."""


def _network_weights(
    state: Mapping[str, torch.Tensor], reference: Mapping[str, torch.Tensor]
) -> dict[str, Any]:
    """The entries of a LightningModule ``state`` that belong to the network, with their prefix removed.

    The module holds the network under some attribute (``net.``); the prefix is found by matching
    one of the network's parameter names, so a rename in the module does not break loading.

    Raises:
        CheckpointError: when the weights do not fit the network (an encoder / fusion / history
            mismatch between the weights and the model config), naming what differs.
    """
    prefix = next((k[: -len(r)] for r in reference for k in state if k.endswith(r)), None)
    if prefix is None:
        raise CheckpointError("the checkpoint holds no MT-LfD network weights")
    weights = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    missing = sorted(set(reference) - set(weights))
    extra = sorted(set(weights) - set(reference))
    shapes = sorted(k for k in set(reference) & set(weights) if weights[k].shape != reference[k].shape)
    if missing or extra or shapes:
        bad = (missing or extra or shapes)[0]
        raise CheckpointError(
            f"the checkpoint's weights do not match its own model config ({len(missing)} missing, "
            f"{len(extra)} unexpected, {len(shapes)} of another shape, e.g. '{bad}')"
        )
    return weights


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Reads a Lightning checkpoint with ``weights_only=True`` (no pickled code runs).

    Raises:
        CheckpointError: the file is missing, unreadable, or lacks ``state_dict`` / model hparams.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt or non-weights-only files
        first_line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise CheckpointError(
            f"checkpoint {path} cannot be read with weights_only=True ({first_line})"
        ) from None
    hparams = ckpt.get("hyper_parameters") if isinstance(ckpt, dict) else None
    if not isinstance(hparams, Mapping) or "model" not in hparams or "state_dict" not in ckpt:
        raise CheckpointError(f"checkpoint {path} has no 'state_dict' and 'hyper_parameters.model'")
    return ckpt


def policy_runtime(kind: str) -> Any:
    """The runtime registered in ``POLICY_RUNTIMES`` for policy artifacts of ``kind`` (``export``).

    A runtime has ``load(path, device) -> Policy`` and ``read_data_spec(path) -> dict``. The export
    runtime lives in :mod:`mtlfd.deploy`, a layer above eval, so eval never imports it: deploy
    registers it, and its built-in module is imported here on first use (as ``load_builtins`` does
    for every registry), which also covers fresh worker processes.

    Raises:
        RegistryError: an unknown kind, naming the registered ones.
    """
    from mtlfd.plugins import load_builtins
    from mtlfd.registries import POLICY_RUNTIMES

    load_builtins("deploy")
    return POLICY_RUNTIMES.get(kind)


class Policy:
    """A trained MT-LfD network driving from live observations.

    Args:
        net: the network (put in eval mode here).
        data_spec: the training data's ``history`` (frames per window), ``height``, ``width`` (pixels).
        name: a label for results (e.g. the checkpoint path).
        device: torch device to run on.
        precision: ``"32"`` or ``"bf16"`` (autocast; the outputs are returned as float32).
        model_cfg: the model config the network was built from (kept for exports).
    """

    def __init__(
        self,
        net: MTLfDNet,
        data_spec: Mapping[str, Any],
        name: str = "policy",
        device: str | torch.device = "cpu",
        precision: str = "32",
        model_cfg: Mapping[str, Any] | None = None,
    ) -> None:
        if precision not in ("32", "bf16"):
            raise ValueError(f"precision must be '32' or 'bf16', got {precision!r}")
        self.net = net.eval().to(device)
        self.device = torch.device(device)
        self.precision = precision
        self.model_cfg = dict(model_cfg or {})
        self._bind_spec(data_spec, name, net.history)

    def _bind_spec(self, data_spec: Mapping[str, Any], name: str, history: int) -> None:
        """Sets what every policy reads from its training data: history, frame size, camera, name.

        Raises:
            CheckpointError: a ``data_spec`` history that is not the network's.
        """
        self.history = int(data_spec.get("history", history))
        if self.history != history:
            raise CheckpointError(
                f"{name}: data_spec history={self.history} frames but the encoder takes {history}"
            )
        self.frame_size = (data_spec.get("height"), data_spec.get("width"))
        self.camera = dict(data_spec.get("camera") or {})
        self.name = name
        self._frames: deque[Any] = deque(maxlen=self.history)
        self.last_output: dict[str, Any] | None = None

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu", precision: str = "32") -> Policy:
        """Rebuilds the network from the checkpoint's hparams and loads its weights (no Hydra, no pickle).

        Raises:
            CheckpointError: a missing / unreadable checkpoint, or weights that do not fit its model config.
        """
        ckpt = load_checkpoint(path)
        hparams = ckpt["hyper_parameters"]
        model_cfg = dict(hparams["model"])
        data_spec = dict(hparams.get("data_spec") or {})
        model_cfg.setdefault("history", data_spec.get("history"))
        try:
            net = build_network(model_cfg)
            net.load_state_dict(_network_weights(ckpt["state_dict"], net.state_dict()))
        except (CheckpointError, KeyError, ValueError) as exc:  # RegistryError is a KeyError
            message = exc.args[0] if exc.args else repr(exc)
            if isinstance(exc, RegistryError):
                message += " (a plugin's component needs that plugin in plugins/ or pip-installed)"
            raise CheckpointError(f"checkpoint {path}: {message}") from None
        return cls(net, data_spec, name=str(path), device=device, precision=precision, model_cfg=model_cfg)

    @classmethod
    def from_export(cls, path: str | Path, device: str = "cpu") -> Policy:
        """A policy driven by an exported artifact (``mtlfd-export``), with the same API as a checkpoint's.

        ONNX artifacts run on onnxruntime, TorchScript ones on ``torch.jit``; both in fp32. The
        runtime is the one registered as ``export`` (:func:`policy_runtime`).

        Args:
            path: the artifact folder, its ``spec.json``, or its model file.
            device: ``cpu`` or ``cuda[:i]`` (onnxruntime's CUDA provider where it is installed).

        Raises:
            ExportError: a missing or unreadable artifact.
        """
        return policy_runtime("export").load(path, device=device)

    def check_frame_shape(self, shape: tuple[int, ...]) -> None:
        """Checks that the env camera's (H, W, 3) frames are the size the network was trained on.

        Raises:
            CheckpointError: naming both sizes, before any episode runs.
        """
        height, width = self.frame_size
        if height is not None and width is not None and tuple(shape[:2]) != (int(height), int(width)):
            raise CheckpointError(
                f"{self.name} was trained on {width}x{height} frames but the env camera renders "
                f"{shape[1]}x{shape[0]}; set the sim camera to the training size"
            )

    def check_env(self, env: Any) -> None:
        """Checks the env camera against the training camera (frame size, field of view) before any episode.

        Raises:
            CheckpointError: another frame size, or another field of view than the training camera.
        """
        self.check_frame_shape(env.observation_space["rgb"].shape)
        trained = self.camera.get("fov_deg")
        sensors = getattr(env.unwrapped, "cfg", None)
        fov = sensors.sensors["rgb"].get("fov_deg") if sensors is not None else None
        if trained is not None and fov is not None and abs(float(trained) - float(fov)) > 1e-6:
            raise CheckpointError(
                f"{self.name} was trained with a {trained} deg camera but the env camera has {fov} deg"
            )

    def reset(self, env: Any = None) -> None:
        """Forgets the frame history (call at every episode start)."""
        self._frames.clear()
        self.last_output = None

    def _window(self, rgb: np.ndarray) -> torch.Tensor:
        """Pushes the current frame and returns the (1, T, 3, H, W) float window, oldest first."""
        frame = (
            torch.from_numpy(np.ascontiguousarray(rgb)).to(self.device).permute(2, 0, 1).float().div_(255.0)
        )
        if not self._frames:
            self._frames.extend([frame] * self.history)
        else:
            self._frames.append(frame)
        return torch.stack(tuple(self._frames)).unsqueeze(0)

    @torch.inference_mode()
    def forward(
        self, obs: Mapping[str, Any], aux_override: Mapping[str, torch.Tensor] | None = None
    ) -> dict[str, Any]:
        """Pushes the observation into the history and runs the network; returns its raw output dict.

        ``aux_override`` replaces what feeds the control path (see :meth:`MTLfDNet.forward`).
        """
        frames = self._window(obs["rgb"])
        speed = torch.as_tensor(np.asarray(obs["speed"], np.float32).reshape(1), device=self.device)
        command = torch.as_tensor(np.asarray(obs["command"], np.int64).reshape(1), device=self.device)
        autocast = (
            torch.autocast(self.device.type, dtype=torch.bfloat16)
            if self.precision == "bf16"
            else nullcontext()
        )
        with autocast:
            override = {k: v.to(self.device) for k, v in (aux_override or {}).items()} or None
            return self.net(frames, speed, command, aux_override=override)

    def act(
        self, obs: Mapping[str, Any], aux_override: Mapping[str, torch.Tensor] | None = None
    ) -> np.ndarray:
        """Observation dict (``rgb`` (H, W, 3) uint8, ``speed``, ``command``) -> (3,) float32 controls.

        ``aux_override``: what feeds the control path instead of the network's auxiliary predictions
        (:class:`mtlfd.eval.intervention.InterventionPolicy`).
        """
        self.last_output = self.forward(obs, aux_override)
        controls = self.last_output["controls"][0]
        if isinstance(controls, torch.Tensor):
            controls = controls.float().cpu().numpy()
        return np.asarray(controls, np.float32)


class ExpertPolicy:
    """The privileged rule-based expert as a policy: the reference every learned policy is compared with.

    It reads the env's privileged world (``env.unwrapped.world``), not the observation.

    Args:
        expert: an ``EXPERTS`` config (``{"type": "rule_based", ...}``); ``None`` = the env's own.
    """

    name = "expert"
    last_output = None

    def __init__(self, expert: Mapping[str, Any] | None = None) -> None:
        self.cfg = dict(expert) if expert else None
        self._env: Any = None
        self._expert: Any = None

    def reset(self, env: Any = None) -> None:
        """Binds to ``env`` and builds a fresh expert (its overtaking state is per episode)."""
        from mtlfd.registries import EXPERTS

        if env is None:
            raise ValueError("ExpertPolicy.reset needs the env (the expert reads its privileged world)")
        self._env = env.unwrapped
        self._expert = EXPERTS.build(self.cfg or dict(self._env.cfg.expert))
        self._expert.reset()

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The expert's clean (steer, throttle, brake) for the current world state."""
        if self._expert is None:
            raise RuntimeError("call reset(env) before act()")
        return np.asarray(self._expert(self._env.world), np.float32)
