"""Sensor depth at the resolution the later stages work at."""
from __future__ import annotations

import cv2
import numpy as np

DEFAULT_FUSION_WIDTH_PX = 320


def fusion_shape(colour_shape: tuple, fusion_width_px: int = DEFAULT_FUSION_WIDTH_PX) -> tuple[int, int]:
    """(H, W) of the depth that segmentation and fusion use for a colour image of `colour_shape`:
    `fusion_width_px` wide (at most the colour width), the colour image's aspect."""
    h, w = colour_shape[:2]
    out_w = min(w, int(fusion_width_px))
    return max(1, round(h * out_w / w)), out_w


def same_aspect(depth_shape: tuple, colour_shape: tuple) -> bool:
    return depth_shape[0] * colour_shape[1] == depth_shape[1] * colour_shape[0]


def at_fusion_resolution(depth_hw: np.ndarray, colour_shape: tuple,
                         fusion_width_px: int = DEFAULT_FUSION_WIDTH_PX) -> np.ndarray:
    """float32 (H, W) metres `depth_hw` resampled to `fusion_shape` (nearest: no depths mixed across
    edges). Depth of another aspect than the colour image is stretched to it (the caller warns)."""
    out_hw = fusion_shape(colour_shape, fusion_width_px)
    if depth_hw.shape == out_hw:
        return depth_hw
    return cv2.resize(depth_hw, out_hw[::-1], interpolation=cv2.INTER_NEAREST)
