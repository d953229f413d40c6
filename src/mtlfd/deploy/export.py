"""Export a trained checkpoint as a self-contained policy artifact (ONNX or TorchScript + a JSON spec).

The artifact is a folder::

    <out>/policy.onnx | policy.pt   the network, from raw camera frames to named outputs
    <out>/spec.json                 camera, history, input / output names, label names, versions

The exported graph starts where the camera ends: ``frames`` is the last ``history`` camera images
as the camera gives them, uint8 (B, T, H, W, 3), oldest first. Everything training did to them
happens inside the graph — the (T, 3) channel stacking, the [0, 1] scaling and the ImageNet
normalisation of :class:`mtlfd.models.MTLfDNet` — so a ROS node or a C++ stack only keeps a ring
buffer of T frames (the first frame repeated at an episode start, as :class:`mtlfd.eval.policy.Policy`
does). ``speed`` is float32 (B,) in m/s and ``command`` int64 (B,) indexes ``names.COMMANDS``.

The outputs are the network's own, by name: ``controls`` (B, 3), ``affordances`` (B, 13,
normalised: multiply by ``spec["affordance_scales"]`` for metres and m/s), ``primitive_logits``
(B, 8), ``presence_logits`` (B, 13) and ``predicted_speed`` (B,; the speed head's ``speed``) where
the model has those heads, and one
``attention.<stage>`` per attention stage of the fusion ((B, K) over feature slots, (B, h, w) over
the encoder grid for ``spatial_attention``, none for ``concat``), so the interpretability overlays
work on exported policies too.
"""

from __future__ import annotations

import copy
import hashlib
import json
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from mtlfd import names
from mtlfd.deploy.runtime import INPUTS, ExportedModel, flat_name
from mtlfd.eval.policy import CheckpointError, Policy
from mtlfd.models import MTLfDNet

#: Export formats and the model file each writes.
FORMATS: dict[str, str] = {"onnx": "policy.onnx", "torchscript": "policy.pt"}
#: Version of the spec.json layout (bumped when a key changes meaning).
SPEC_VERSION = 1
#: ONNX opset of the exported graphs (onnxruntime >= 1.16 runs it).
OPSET = 18
#: Largest control difference the export accepts between the artifact and the checkpoint (fp32).
PARITY_TOL = 1e-4


def flat_outputs(out: Mapping[str, Any]) -> dict[str, Any]:
    """A network output dict as the graph's named outputs: ``controls`` first, then the other tensors
    in the network's order (``affordances``, ``primitive_logits``, and ``presence_logits`` /
    ``predicted_speed`` where the model has those heads), then ``attention.<stage>`` per stage."""
    flat = {flat_name(k): v for k, v in out.items() if k != "attention"}
    flat = {"controls": flat.pop("controls"), **flat}
    flat.update({f"attention.{k}": v for k, v in (out.get("attention") or {}).items()})
    return flat


class DeployableNet(nn.Module):
    """An :class:`MTLfDNet` behind the deployment interface: raw uint8 frames in, a tuple of outputs out.

    Args:
        net: the trained network (eval mode).
        outputs: the graph's output names (the keys of :func:`flat_outputs` of one of its outputs).
    """

    def __init__(self, net: MTLfDNet, outputs: Sequence[str]) -> None:
        super().__init__()
        # a copy whose normalisation also does the [0, 1] scaling: (x / 255 - mean) / std equals
        # (x - 255 mean) / (255 std), one pass fewer over the (T, H, W, 3) window per step (measured:
        # the preprocessing is ~a quarter of small_cnn's onnxruntime step at 320x180)
        self.net = copy.deepcopy(net)
        self.net.mean.mul_(255.0)
        self.net.std.mul_(255.0)
        self.output_names = tuple(outputs)

    def forward(
        self, frames: torch.Tensor, speed: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, ...]:
        """uint8 (B, T, H, W, 3) frames, (B,) m/s, (B,) int64 -> the outputs of :attr:`output_names`."""
        flat = flat_outputs(self.net(frames.permute(0, 1, 4, 2, 3).float(), speed, command))
        return tuple(flat[name] for name in self.output_names)


def check_format(fmt: str) -> str:
    """Returns ``fmt`` if it is an export format.

    Raises:
        ValueError: one sentence naming the value and the valid formats.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format={fmt!r} is not an export format; choose one of {', '.join(FORMATS)}")
    return fmt


def example_inputs(history: int, height: int, width: int, batch: int = 2, seed: int = 0) -> tuple:
    """A random window of the export's input layout (batch 2: a size-1 batch would be traced as fixed)."""
    g = torch.Generator().manual_seed(seed)
    frames = torch.randint(0, 256, (batch, history, height, width, 3), generator=g, dtype=torch.uint8)
    speed = torch.rand(batch, generator=g) * names.SPEED_CAP_MS
    command = torch.randint(0, len(names.COMMANDS), (batch,), generator=g)
    return frames, speed, command


def _write_onnx(model: DeployableNet, example: tuple, path: Path) -> None:
    """torch's dynamo ONNX exporter, with a dynamic batch axis on every input and output."""
    batch = torch.export.Dim("batch", min=1, max=4096)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            model,
            example,
            input_names=list(INPUTS),
            output_names=list(model.output_names),
            dynamic_shapes=({0: batch}, {0: batch}, {0: batch}),
            opset_version=OPSET,
            dynamo=True,
            verbose=False,
        )
    program.save(str(path))


def _write_torchscript(model: DeployableNet, example: tuple, path: Path, spec: dict[str, Any]) -> None:
    """A traced TorchScript module; the spec also travels inside the file (``extra_files``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about the Python-side shape check
        traced = torch.jit.trace(model, example, check_trace=False)
    torch.jit.save(traced, str(path), _extra_files={"spec.json": json.dumps(spec)})


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def build_spec(policy: Policy, model: DeployableNet, fmt: str, checkpoint: Path) -> dict[str, Any]:
    """The spec.json of an export: everything a consumer needs besides the model file."""
    import mtlfd

    trained = policy.data_spec
    height, width, history = trained.height, trained.width, trained.history
    return {
        "spec_version": SPEC_VERSION,
        "format": fmt,
        "model_file": FORMATS[fmt],
        **trained.to_dict(),  # history, height, width, camera, affordances, schema_version
        "camera": {**trained.camera, "width": width, "height": height},
        "inputs": {
            "frames": {
                "shape": ["batch", history, height, width, 3],
                "dtype": "uint8",
                "meaning": "last `history` camera images, oldest first, RGB",
            },
            "speed": {"shape": ["batch"], "dtype": "float32", "meaning": "ego speed, m/s"},
            "command": {"shape": ["batch"], "dtype": "int64", "meaning": "index into names.commands"},
        },
        "outputs": list(model.output_names),
        "names": {
            "commands": list(names.COMMANDS),
            "controls": list(names.CONTROLS),
            "affordances": list(names.AFFORDANCES),
            "primitives": list(names.PRIMITIVES),
        },
        "affordance_scales": [float(s) for s in names.affordance_scales()],
        "model": policy.model_cfg,
        "source": {"checkpoint": str(checkpoint), "sha256": _sha256(checkpoint)},
        "versions": {"mtlfd": mtlfd.__version__, "torch": torch.__version__, "onnx_opset": OPSET},
    }


def export_checkpoint(checkpoint: str | Path, out_dir: str | Path, fmt: str = "onnx") -> Path:
    """Exports a Lightning checkpoint to ``out_dir`` and checks the artifact against it.

    The artifact is run on a random window (batch 2) by :class:`~mtlfd.deploy.runtime.ExportedModel`
    and its outputs are compared with the checkpoint's network; the differences are stored in the
    spec under ``check``.

    Args:
        checkpoint: a checkpoint written by training (weights-only loadable).
        out_dir: the artifact folder (created; an older artifact there is replaced).
        fmt: ``onnx`` or ``torchscript``.

    Returns:
        The path of ``spec.json``.

    Raises:
        ValueError: an unknown format (before the checkpoint is read).
        CheckpointError: a missing / unreadable checkpoint, one built from a component that is not
            registered (e.g. a plugin that is not loaded), or one without a training camera size.
        RuntimeError: the artifact's controls differ from the checkpoint's by more than
            :data:`PARITY_TOL`.
    """
    check_format(fmt)
    checkpoint = Path(checkpoint)
    policy = Policy.from_checkpoint(checkpoint)
    trained = policy.data_spec
    if trained.height is None or trained.width is None:
        raise CheckpointError(
            f"checkpoint {checkpoint} has no data_spec height/width, so the export cannot fix its camera"
        )
    example = example_inputs(policy.history, trained.height, trained.width)
    with torch.no_grad():
        sample = policy.net(example[0].permute(0, 1, 4, 2, 3).float() / 255, *example[1:])
    expected = {k: v.numpy() for k, v in flat_outputs(sample).items()}
    model = DeployableNet(policy.net, tuple(expected)).eval()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = build_spec(policy, model, fmt, checkpoint)
    if fmt == "onnx":
        _write_onnx(model, example, out / FORMATS[fmt])
    else:
        _write_torchscript(model, example, out / FORMATS[fmt], spec)
    (out / "spec.json").write_text(json.dumps(spec, indent=2))
    got = ExportedModel(out).run(*(t.numpy() for t in example))
    spec["check"] = {
        "window": "random uint8 frames, batch 2, seed 0",
        "max_abs_diff": {k: float(np.abs(got[k] - expected[k]).max()) for k in model.output_names},
    }
    (out / "spec.json").write_text(json.dumps(spec, indent=2))
    if spec["check"]["max_abs_diff"]["controls"] > PARITY_TOL:
        raise RuntimeError(
            f"the {fmt} export of {checkpoint} differs from it by "
            f"{spec['check']['max_abs_diff']['controls']:.2e} in controls (tolerance {PARITY_TOL:g})"
        )
    return out / "spec.json"
