"""Wall segmentation scores (the paper's wall IoU and wall F1) and the geometric reference labels.

Scores are accumulated over all evaluated pixels of all frames (dataset-level counts, not a mean of
per-frame scores). Pixels outside the reference's valid mask are not scored.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..types import LABEL_WALL
from .geometric import GeometricSegmenter, world_normals


@dataclass(frozen=True)
class WallScores:
    """wall_iou = TP / (TP + FP + FN), wall_f1 = 2 TP / (2 TP + FP + FN), precision, recall over the
    scored pixels; n_frames and n_pixels scored; pixel_accuracy over all four classes."""

    wall_iou: float
    wall_f1: float
    precision: float
    recall: float
    pixel_accuracy: float
    n_frames: int
    n_pixels: int

    def as_dict(self) -> dict:
        return {'wall_iou': self.wall_iou, 'wall_f1': self.wall_f1, 'precision': self.precision,
                'recall': self.recall, 'pixel_accuracy': self.pixel_accuracy, 'n_frames': self.n_frames,
                'n_pixels': self.n_pixels}


class WallScorer:
    """Accumulates wall true/false positives and negatives over frames."""

    def __init__(self) -> None:
        self.tp = self.fp = self.fn = self.correct = self.n_pixels = self.n_frames = 0

    def add(self, predicted_hw: np.ndarray, reference_hw: np.ndarray, valid_hw: np.ndarray | None = None) -> None:
        """predicted_hw, reference_hw: (H, W) label codes; valid_hw: (H, W) bool pixels to score (all if None)."""
        if predicted_hw.shape != reference_hw.shape or (valid_hw is not None and valid_hw.shape != reference_hw.shape):
            raise InputError(f'predicted labels {predicted_hw.shape}, reference {reference_hw.shape} and mask '
                             f'{None if valid_hw is None else valid_hw.shape} must have the same size')
        valid_hw = np.ones(reference_hw.shape, bool) if valid_hw is None else valid_hw.astype(bool)
        pred_wall, ref_wall = (predicted_hw == LABEL_WALL) & valid_hw, (reference_hw == LABEL_WALL) & valid_hw
        self.tp += int(np.count_nonzero(pred_wall & ref_wall))
        self.fp += int(np.count_nonzero(pred_wall & ~ref_wall))
        self.fn += int(np.count_nonzero(~pred_wall & ref_wall))
        self.correct += int(np.count_nonzero((predicted_hw == reference_hw) & valid_hw))
        self.n_pixels += int(np.count_nonzero(valid_hw))
        self.n_frames += 1

    def scores(self) -> WallScores:
        if self.n_pixels == 0:
            raise InputError('no pixel was scored: the reference had no valid pixels (no depth or no frames?)')
        tp, fp, fn = self.tp, self.fp, self.fn
        return WallScores(wall_iou=tp / max(tp + fp + fn, 1), wall_f1=2 * tp / max(2 * tp + fp + fn, 1),
                          precision=tp / max(tp + fp, 1), recall=tp / max(tp + fn, 1),
                          pixel_accuracy=self.correct / self.n_pixels, n_frames=self.n_frames, n_pixels=self.n_pixels)


def geometric_reference(segmenter: GeometricSegmenter, depth_hw: np.ndarray, K_33: np.ndarray,
                        world_T_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Geometric labels of a depth frame and the pixels they can be trusted on.

    Args:
        segmenter: the labeller, fed the frames in order (it tracks floor and ceiling heights).
        depth_hw: (H, W) float32 metres, 0 = no measurement. K_33: intrinsics; world_T_cam: 4x4 z-up pose.
    Returns:
        labels_hw (H, W) uint8 and valid_hw (H, W) bool: depth present with a well-defined normal
        (not at a depth edge); elsewhere the label is only the labeller's 'other' fallback.
    """
    labels_hw = segmenter.segment(depth_hw, K_33, world_T_cam)
    c = segmenter.config
    _, _, valid_hw = world_normals(depth_hw, K_33, world_T_cam, c.normal_step_px, c.max_depth_jump)
    return labels_hw, valid_hw
