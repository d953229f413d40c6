"""Interpretability views: the front camera with what the network believes, frame by frame.

Each video frame is the camera image (scaled up) with, beside it, the predicted vs true affordances
(raw units), the predicted primitive probabilities, and below it the command, the controls (predicted
and, when known, the expert's) and the weights of both attention stages — speed and command
attending over the image, predicted affordances and primitives attending over the observation. Slot
attention (``fusion=attention``, (K,) weights per stage) is drawn as heat strips; spatial attention
(``fusion=spatial_attention``, (h, w) maps over the encoder grid) is drawn *over the camera image*, one
thumbnail per stage, each grid cell tinted by its weight relative to uniform (blue: below, red: twice
uniform or more). That is the paper's transparency claim made visible: you can watch where in the
image the command looks at a junction.

Used by ``mtlfd-evaluate ... video=true`` (closed-loop rollouts) and by the training callback
:class:`mtlfd.training.callbacks.AttentionClipCallback` (a clip of the validation sequence). It needs
only :mod:`mtlfd.names`, numpy and OpenCV, so it sits in the shared base below both (training may not
import eval); a network output is read as a plain dict of arrays or tensors.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mtlfd.names import AFFORDANCES, COMMANDS, CONTROLS, PRIMITIVES, affordance_scales

#: The attention stages in drawing order: stage 1 (over the image feature), stage 2 (over the observation).
ATTENTION_KEYS: tuple[str, ...] = ("speed", "command", "affordances", "primitives")

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_ROW = 15  # pixels per text row
_WHITE, _GREY, _GREEN, _ORANGE, _CYAN = (
    (235, 235, 235),
    (130, 130, 130),
    (90, 200, 90),
    (240, 160, 40),
    (80, 200, 230),
)


@dataclass
class FrameInfo:
    """What one overlay frame shows (numpy arrays; ``None`` hides a field).

    Attributes:
        rgb: (H, W, 3) uint8 camera frame (the current one).
        command: index into ``names.COMMANDS``.
        speed: ego speed, m/s.
        controls: (3,) predicted (steer, throttle, brake).
        expert_controls: (3,) the expert's (steer, throttle, brake) at this frame, when known.
        affordances: (A,) predicted affordances in raw units (m, m/s, fractions).
        true_affordances: (A,) ground truth in raw units; ``affordance_mask`` (A,) marks valid entries.
        primitive_probs: (8,) sigmoid of the primitive logits.
        presence_probs: (A,) predicted presence probabilities (networks with presence heads).
        attention: stage name -> (K,) slot weights or (h, w) spatial map (a concat network has none).
    """

    rgb: np.ndarray
    command: int
    speed: float
    controls: np.ndarray
    expert_controls: np.ndarray | None = None
    affordances: np.ndarray | None = None
    true_affordances: np.ndarray | None = None
    affordance_mask: np.ndarray | None = None
    primitive_probs: np.ndarray | None = None
    presence_probs: np.ndarray | None = None
    attention: Mapping[str, np.ndarray] = field(default_factory=dict)


def frame_info_from_output(
    rgb: np.ndarray, command: int, speed: float, output: Mapping[str, Any], index: int = 0, **truth: Any
) -> FrameInfo:
    """Builds a :class:`FrameInfo` from sample ``index`` of a network output dict (tensors or arrays).

    The network's affordances are normalised; they are scaled back to raw units here.
    """

    def row(value: Any) -> np.ndarray:
        array = value.detach().float().cpu().numpy() if hasattr(value, "detach") else np.asarray(value)
        return array[index]

    attention = {k: row(v) for k, v in (output.get("attention") or {}).items() if v is not None}
    presence = output.get("presence_logits")
    return FrameInfo(
        rgb=rgb,
        command=int(command),
        speed=float(speed),
        controls=row(output["controls"]),
        affordances=row(output["affordances"]) * np.asarray(affordance_scales()),
        primitive_probs=_sigmoid(row(output["primitive_logits"])),
        presence_probs=None if presence is None else _sigmoid(row(presence)),
        attention=attention,
        **truth,
    )


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _text(img: np.ndarray, text: str, x: int, y: int, color: tuple[int, int, int] = _WHITE) -> None:
    cv2.putText(img, text, (x, y), _FONT, 0.38, color, 1, cv2.LINE_AA)


def _hbar(
    img: np.ndarray, x: int, y: int, w: int, value: float, color: tuple[int, int, int], signed: bool = False
) -> None:
    """A horizontal bar of ``value`` in [0, 1] (or [-1, 1] from the middle when ``signed``)."""
    cv2.rectangle(img, (x, y - 9), (x + w, y), (60, 60, 60), -1)
    value = float(np.clip(value, -1.0 if signed else 0.0, 1.0))
    if signed:
        mid = x + w // 2
        cv2.rectangle(img, (mid, y - 9), (mid + int(value * w / 2), y), color, -1)
    else:
        cv2.rectangle(img, (x, y - 9), (x + int(value * w), y), color, -1)


def _heat_strip(img: np.ndarray, x: int, y: int, w: int, weights: np.ndarray) -> None:
    """K attention weights as a strip of cells, blue (0) -> orange (>= twice uniform, 2/K).

    Uniform attention (1/K each) is drawn mid-way, so a flat strip reads as "not attending".
    """
    weights = np.asarray(weights, dtype=np.float64).reshape(-1)
    k = max(len(weights), 1)
    cell = max(w / k, 1.0)
    for i, value in enumerate(weights):
        level = int(255 * np.clip(value * k / 2.0, 0.0, 1.0))
        x0, x1 = x + int(i * cell), x + int((i + 1) * cell) - 1
        cv2.rectangle(img, (x0, y - 10), (max(x0, x1), y), (level, level // 2, 255 - level), -1)


def _affordance_panel(panel: np.ndarray, info: FrameInfo, y: int) -> int:
    for text, x in (("affordance", 6), ("pred", 180), ("true", 235)):
        _text(panel, text, x, y, _CYAN)
    y += _ROW
    for i, name in enumerate(AFFORDANCES):
        _text(panel, name, 6, y)
        if info.affordances is not None:
            # an object the presence head thinks absent: its value is shown grey
            absent = info.presence_probs is not None and info.presence_probs[i] < 0.5
            _text(panel, f"{info.affordances[i]:6.1f}", 175, y, _GREY if absent else _ORANGE)
        if info.true_affordances is not None:
            valid = info.affordance_mask is None or bool(info.affordance_mask[i])
            _text(panel, f"{info.true_affordances[i]:6.1f}" if valid else "   -", 230, y, _GREEN)
        y += _ROW
    return y


def _primitive_panel(panel: np.ndarray, info: FrameInfo, y: int) -> int:
    _text(panel, "primitive (p)", 6, y, _CYAN)
    y += _ROW
    for i, name in enumerate(PRIMITIVES):
        p = 0.0 if info.primitive_probs is None else float(info.primitive_probs[i])
        _text(panel, name, 6, y, _WHITE if p >= 0.5 else _GREY)
        _text(panel, f"{p:4.2f}", 95, y, _WHITE if p >= 0.5 else _GREY)
        _hbar(panel, 130, y, 150, p, _GREEN)
        y += _ROW
    return y


def _bottom_panel(width: int, info: FrameInfo) -> np.ndarray:
    rows = 2 + len(CONTROLS) + len(ATTENTION_KEYS)
    bar = (width - 230) // 2
    panel = np.full((rows * _ROW + 8, width, 3), 25, np.uint8)
    y = _ROW
    _text(panel, f"command: {COMMANDS[info.command]:<9} speed: {info.speed:5.1f} m/s", 6, y, _CYAN)
    y += _ROW
    _text(panel, "control   predicted (orange) / expert (green)", 6, y, _GREY)
    y += _ROW
    for i, name in enumerate(CONTROLS):
        signed = name == "steer"
        _text(panel, name, 6, y)
        _text(panel, f"{info.controls[i]:+5.2f}", 60, y, _ORANGE)
        _hbar(panel, 110, y, bar, info.controls[i], _ORANGE, signed)
        if info.expert_controls is not None:
            _text(panel, f"{info.expert_controls[i]:+5.2f}", 120 + bar, y, _GREEN)
            _hbar(panel, 170 + bar, y, bar, info.expert_controls[i], _GREEN, signed)
        y += _ROW
    for key in ATTENTION_KEYS:
        stage = "1" if key in ("speed", "command") else "2"
        _text(panel, f"attn{stage} {key}", 6, y)
        if key in info.attention and np.ndim(info.attention[key]) == 2:
            _text(panel, "(spatial map: drawn over the camera below)", 120, y, _GREY)
        elif key in info.attention:
            _heat_strip(panel, 120, y, width - 130, info.attention[key])
        else:
            _text(panel, "(no attention in this fusion)", 120, y, _GREY)
        y += _ROW
    return panel


def attention_overlay(rgb: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The camera image (H, W, 3) uint8 with an (h, w) attention map blended over it.

    Each grid cell covers its share of the image (nearest-neighbour, so the cells stay visible) and is
    coloured by ``weight * h * w / 2`` clipped to [0, 1] (JET): uniform attention is mid-scale (green),
    blue below it, red at twice uniform or more.
    """
    weights = np.asarray(weights, dtype=np.float32)
    level = np.clip(weights * weights.size / 2.0, 0.0, 1.0)
    heat = cv2.resize(level, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST)
    colour = cv2.applyColorMap((heat * 255).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1]
    return (0.55 * rgb.astype(np.float32) + 0.45 * colour).astype(np.uint8)


def _spatial_row(cam: np.ndarray, info: FrameInfo, width: int) -> np.ndarray | None:
    """One thumbnail per stage with a spatial map: the camera with that map over it, labelled."""
    keys = [k for k in ATTENTION_KEYS if k in info.attention and np.ndim(info.attention[k]) == 2]
    if not keys:
        return None
    thumb_w = width // len(ATTENTION_KEYS)
    thumb_h = int(cam.shape[0] * thumb_w / cam.shape[1])
    row = np.full((thumb_h + _ROW + 4, width, 3), 25, np.uint8)
    small = cv2.resize(cam, (thumb_w, thumb_h), interpolation=cv2.INTER_AREA)
    for i, key in enumerate(keys):
        row[_ROW + 4 :, i * thumb_w : (i + 1) * thumb_w] = attention_overlay(small, info.attention[key])
        _text(row, f"attn {key}", i * thumb_w + 6, _ROW)
    return row


def render_frame(info: FrameInfo, scale: float | None = None) -> np.ndarray:
    """One overlay frame, (H', W', 3) uint8 RGB: camera (scaled to >= 480 px wide) + labels + controls,
    and a row of camera thumbnails with the spatial attention maps over them when there are any."""
    rgb = np.ascontiguousarray(info.rgb[..., :3], dtype=np.uint8)
    scale = scale or max(2.0, 480.0 / rgb.shape[1])  # small training cameras still read at 480 px
    cam = cv2.resize(
        rgb, (int(rgb.shape[1] * scale), int(rgb.shape[0] * scale)), interpolation=cv2.INTER_NEAREST
    )
    side_h = (len(AFFORDANCES) + len(PRIMITIVES) + 3) * _ROW
    side = np.full((max(cam.shape[0], side_h), 300, 3), 25, np.uint8)
    y = _affordance_panel(side, info, _ROW)
    _primitive_panel(side, info, y + 4)
    top = np.full((side.shape[0], cam.shape[1] + side.shape[1], 3), 25, np.uint8)
    top[: cam.shape[0], : cam.shape[1]] = cam
    top[:, cam.shape[1] :] = side
    parts = [top, _bottom_panel(top.shape[1], info)]
    spatial = _spatial_row(cam, info, top.shape[1])
    if spatial is not None:
        parts.append(spatial)
    return np.concatenate(parts, axis=0)


def write_clip(frames: Sequence[np.ndarray], path: str | Path, fps: float = 6.0) -> Path:
    """Writes RGB frames as a GIF (imageio) or MP4 (OpenCV's encoder, no ffmpeg needed), by suffix.

    Raises:
        ValueError: for no frames or a suffix other than ``.gif`` / ``.mp4``.
    """
    path = Path(path)
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        import imageio.v3 as iio

        iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
    elif path.suffix == ".mp4":
        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        writer.release()
    else:
        raise ValueError(f"clip {path} must end in .gif or .mp4")
    return path
