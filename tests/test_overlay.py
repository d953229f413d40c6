"""Overlay frames and clip writing: what is drawn depends on what the network said."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from mtlfd.names import AFFORDANCES, PRIMITIVES
from mtlfd.overlay import (
    FrameInfo,
    attention_overlay,
    frame_info_from_output,
    render_frame,
    write_clip,
)


def _info(steer: float = 0.0, attention: dict[str, np.ndarray] | None = None) -> FrameInfo:
    rng = np.random.default_rng(0)
    return FrameInfo(
        rgb=rng.integers(0, 255, (36, 64, 3), dtype=np.uint8),
        command=1,
        speed=7.5,
        controls=np.array([steer, 0.5, 0.0], np.float32),
        expert_controls=np.array([0.1, 0.4, 0.0], np.float32),
        affordances=np.full(len(AFFORDANCES), 12.0),
        true_affordances=np.full(len(AFFORDANCES), 10.0),
        affordance_mask=np.arange(len(AFFORDANCES)) % 2 == 0,
        primitive_probs=np.linspace(0, 1, len(PRIMITIVES)),
        attention=attention if attention is not None else {"speed": np.ones(8) / 8, "command": np.eye(8)[2]},
    )


def test_frame_changes_with_controls_and_attention() -> None:
    base = render_frame(_info())
    assert base.dtype == np.uint8 and base.ndim == 3 and base.shape[1] > 2 * 64
    assert not np.array_equal(base, render_frame(_info(steer=-0.8)))
    assert not np.array_equal(
        base, render_frame(_info(attention={"speed": np.eye(8)[5], "command": np.eye(8)[2]}))
    )


def test_frame_info_from_network_output_denormalises() -> None:
    output = {
        "controls": np.array([[0.2, 0.3, 0.0]]),
        "affordances": np.full((1, len(AFFORDANCES)), 0.5),
        "primitive_logits": np.zeros((1, len(PRIMITIVES))),
        "attention": {"command": np.eye(4)[None, 1]},
    }
    info = frame_info_from_output(np.zeros((36, 64, 3), np.uint8), 2, 3.0, output)
    assert info.affordances[0] == pytest.approx(25.0)  # lead_distance: 0.5 * 50 m
    assert info.primitive_probs == pytest.approx(np.full(len(PRIMITIVES), 0.5))
    assert info.attention["command"].tolist() == [0, 1, 0, 0]


def test_spatial_attention_is_drawn_over_the_camera() -> None:
    """A (h, w) map tints the camera cell it points at; the frame grows a row of thumbnails."""
    rgb = np.full((36, 64, 3), 128, np.uint8)
    left = np.zeros((2, 4))
    left[0, 0] = 1.0  # all weight on the top-left cell
    overlay = attention_overlay(rgb, left)
    assert overlay.shape == rgb.shape
    top_left, bottom_right = overlay[:18, :16].mean((0, 1)), overlay[18:, 48:].mean((0, 1))
    assert top_left[0] > top_left[2] and bottom_right[2] > bottom_right[0]  # red where attended, blue not
    maps = {k: left for k in ("speed", "command", "affordances", "primitives")}
    spatial, slots = render_frame(_info(attention=maps)), render_frame(_info())
    assert spatial.shape[1] == slots.shape[1] and spatial.shape[0] > slots.shape[0]
    right = np.zeros((2, 4))
    right[1, 3] = 1.0
    assert not np.array_equal(spatial, render_frame(_info(attention={**maps, "command": right})))


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_write_clip(tmp_path: Path, suffix: str) -> None:
    frames = [render_frame(_info(steer=s)) for s in np.linspace(-1, 1, 4)]
    path = write_clip(frames, tmp_path / f"clip{suffix}", fps=6)
    assert path.stat().st_size > 1000
    if suffix == ".gif":
        assert iio.imread(path).shape[0] == 4


def test_write_clip_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no frames"):
        write_clip([], tmp_path / "a.gif")
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        write_clip([np.zeros((4, 4, 3), np.uint8)], tmp_path / "a.avi")
