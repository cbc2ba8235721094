"""Inference of the wall segmentation network, optionally gated by the depth geometry.

The network sees the image resized to `input_wh` (NetworkSegConfig, 320x256 by default); its class
probabilities are resized back to the image. With depth, K and pose, the geometric labeller also runs and gates the
network: where the geometry is sure a surface is floor or ceiling it wins, and the network's wall
probability needs less evidence on surfaces the geometry calls wall and more on the rest.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ..errors import InputError
from ..types import LABEL_CEILING, LABEL_FLOOR, LABEL_WALL
from .geometric import GeometricSegmenter
from .labeller import NetworkSegConfig
from .pspnet import PSPNet, inference_copy, normalize_rgb


@dataclass(frozen=True, eq=False)
class Segmentation:
    """labels_hw: (H, W) uint8 codes (0 other, 1 floor, 2 wall, 3 ceiling); wall_probability_hw:
    (H, W) float32 network wall probability; geometric_hw: (H, W) uint8 geometric labels, or None
    when no depth was given; layout_floor_hw: (H, W) bool, the empty room's floor (a network with a
    layout head; None without one)."""

    labels_hw: np.ndarray
    wall_probability_hw: np.ndarray
    geometric_hw: np.ndarray | None
    layout_floor_hw: np.ndarray | None = None


class NetworkSegmenter:
    """Floor/wall/ceiling/other labels of RGB frames from a trained PSPNet (see weights.load_segmentation_model).

    `geometric` is the depth labeller used for gating (a default one when None); it keeps floor and
    ceiling heights between frames, so feed one stream's frames in order. The segmenter runs its own
    `inference_copy` of the model (batch norms folded, channels-last), so the model passed in is
    left as it is and may go on training.
    """

    def __init__(self, model: PSPNet, config: NetworkSegConfig = NetworkSegConfig(),
                 geometric: GeometricSegmenter | None = None):
        self.model = inference_copy(model)
        self.config = config
        self.geometric = GeometricSegmenter() if geometric is None else geometric
        self.device = next(model.parameters()).device

    def probabilities(self, rgb_hw3: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W, 4) float32 class probabilities."""
        return self.outputs(rgb_hw3)[..., :self.model.config.num_classes]

    def outputs(self, rgb_hw3: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W, num_classes [+ 1]) float32: the class probabilities, then the
        probability of the empty room's floor where the network has a layout head."""
        rgb_hw3 = np.asarray(rgb_hw3)
        if rgb_hw3.ndim != 3 or rgb_hw3.shape[2] != 3 or rgb_hw3.dtype != np.uint8:
            raise InputError(f'segmentation needs an (H, W, 3) uint8 RGB image, got {rgb_hw3.shape} {rgb_hw3.dtype}')
        h, w = rgb_hw3.shape[:2]
        input_hw3 = cv2.resize(rgb_hw3, self.config.input_wh, interpolation=cv2.INTER_AREA) \
            if (w, h) != self.config.input_wh else rgb_hw3
        with torch.inference_mode():
            rgb_b3hw = normalize_rgb(torch.from_numpy(np.require(input_hw3, requirements=('C', 'W')))[None].to(self.device))
            rgb_b3hw = rgb_b3hw.contiguous(memory_format=torch.channels_last)
            logits_bkhw = self.model(rgb_b3hw)
            k = self.model.config.num_classes
            probs_bkhw = torch.cat([torch.softmax(logits_bkhw[:, :k], dim=1), torch.sigmoid(logits_bkhw[:, k:])], dim=1)
            probs_hwk = probs_bkhw[0].permute(1, 2, 0).float().cpu().numpy()
        if (w, h) != self.config.input_wh:
            probs_hwk = cv2.resize(probs_hwk, (w, h), interpolation=cv2.INTER_LINEAR)
        return probs_hwk

    def segment_full(self, rgb_hw3: np.ndarray, depth_hw: np.ndarray | None = None, K_33: np.ndarray | None = None,
                     world_T_cam: np.ndarray | None = None) -> Segmentation:
        """Labels, wall probability and (with depth) the geometric labels of one frame.

        Args:
            rgb_hw3: (H, W, 3) uint8 RGB.
            depth_hw: optional (H, W) float32 metres (0 = none), registered to the RGB; needs K_33 (3x3)
                and world_T_cam (4x4, optical -> z-up world) too.
        """
        outputs_hwk = self.outputs(rgb_hw3)
        c = self.config
        k = self.model.config.num_classes
        layout_floor_hw = outputs_hwk[..., k] > c.layout_threshold if self.model.config.layout_head else None
        wall_probability_hw = outputs_hwk[..., LABEL_WALL]
        others_hwk = outputs_hwk[..., :k].copy()
        others_hwk[..., LABEL_WALL] = -1.0
        labels_hw = np.argmax(others_hwk, axis=-1).astype(np.uint8)    # best non-wall class
        if depth_hw is None:
            labels_hw[wall_probability_hw > c.wall_threshold] = LABEL_WALL
            return Segmentation(labels_hw, wall_probability_hw, None, layout_floor_hw)
        if K_33 is None or world_T_cam is None:
            raise InputError('geometry gating needs K_33 and world_T_cam with the depth: pass all three or none')
        if depth_hw.shape != rgb_hw3.shape[:2]:
            raise InputError(f'depth {depth_hw.shape} and RGB {rgb_hw3.shape[:2]} differ in size: register the depth '
                             'to the colour image first')
        geometric_hw = self.geometric.segment(depth_hw, np.asarray(K_33), np.asarray(world_T_cam))
        has_depth_hw = depth_hw > 0
        threshold_hw = np.where(~has_depth_hw, c.wall_threshold,
                                np.where(geometric_hw == LABEL_WALL, c.geometric_wall_threshold,
                                         c.geometric_other_threshold)).astype(np.float32)
        labels_hw[wall_probability_hw > threshold_hw] = LABEL_WALL
        level_hw = has_depth_hw & ((geometric_hw == LABEL_FLOOR) | (geometric_hw == LABEL_CEILING))
        labels_hw[level_hw] = geometric_hw[level_hw]
        return Segmentation(labels_hw, wall_probability_hw, geometric_hw, layout_floor_hw)

    def segment(self, rgb_hw3: np.ndarray, depth_hw: np.ndarray | None = None, K_33: np.ndarray | None = None,
                world_T_cam: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3) uint8 RGB [+ depth, K, pose] -> (H, W) uint8 labels; see `segment_full`."""
        return self.segment_full(rgb_hw3, depth_hw, K_33, world_T_cam).labels_hw
