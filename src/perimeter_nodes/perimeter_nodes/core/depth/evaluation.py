"""Accuracy of an estimated depth map against reference (sensor) depth, on the pixels it keeps."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import InputError

EVAL_MIN_DEPTH_M = 0.5
EVAL_MAX_DEPTH_M = 5.0


@dataclass(frozen=True)
class DepthErrorSums:
    """Pixel sums behind the metrics, so that frames can be pooled by adding them.

    n_reference: valid reference pixels within [min, max] metres.
    n_kept: those of them where the method gave a depth (> 0).
    sum_abs_rel: sum over kept pixels of |d - d_ref| / d_ref.
    sum_sq_m2: sum over kept pixels of (d - d_ref)^2, square metres.
    """

    n_reference: int = 0
    n_kept: int = 0
    sum_abs_rel: float = 0.0
    sum_sq_m2: float = 0.0

    def __add__(self, other: 'DepthErrorSums') -> 'DepthErrorSums':
        return DepthErrorSums(self.n_reference + other.n_reference, self.n_kept + other.n_kept,
                              self.sum_abs_rel + other.sum_abs_rel, self.sum_sq_m2 + other.sum_sq_m2)

    def metrics(self) -> 'DepthMetrics':
        """Pooled metrics (NaN errors when no pixel was kept)."""
        kept = max(self.n_kept, 1)
        return DepthMetrics(
            abs_rel=self.sum_abs_rel / kept if self.n_kept else float('nan'),
            rmse_m=float(np.sqrt(self.sum_sq_m2 / kept)) if self.n_kept else float('nan'),
            kept_fraction=self.n_kept / self.n_reference if self.n_reference else float('nan'),
            n_reference=self.n_reference, n_kept=self.n_kept)


@dataclass(frozen=True)
class DepthMetrics:
    """abs_rel: mean |d - d_ref| / d_ref on kept pixels; rmse_m: RMSE on kept pixels, metres;
    kept_fraction: kept / valid reference pixels in range; n_reference, n_kept: pixel counts."""

    abs_rel: float
    rmse_m: float
    kept_fraction: float
    n_reference: int
    n_kept: int


def reference_at(reference_depth_hw: np.ndarray, height: int, width: int) -> np.ndarray:
    """Reference depth (metres, 0 = invalid) resampled to `height` x `width` by nearest neighbour,
    so that no depth is interpolated across an edge or with invalid pixels."""
    if reference_depth_hw.shape == (height, width):
        return reference_depth_hw
    return cv2.resize(reference_depth_hw, (width, height), interpolation=cv2.INTER_NEAREST)


def depth_error_sums(depth_hw: np.ndarray, reference_depth_hw: np.ndarray, min_depth_m: float = EVAL_MIN_DEPTH_M,
                     max_depth_m: float = EVAL_MAX_DEPTH_M) -> DepthErrorSums:
    """Error sums of one frame.

    Args:
        depth_hw: float32 (H, W) estimated depth, metres, 0 = no estimate.
        reference_depth_hw: float32 (H, W) reference depth, metres, 0 = invalid (see `reference_at`).
        min_depth_m, max_depth_m: range of reference depths that count.

    Returns:
        DepthErrorSums of the reference pixels in range and the kept pixels among them.
    """
    if depth_hw.shape != reference_depth_hw.shape:
        raise InputError(f'estimate {depth_hw.shape} and reference {reference_depth_hw.shape} differ in size: '
                         'resample the reference with reference_at first')
    in_range_hw = np.isfinite(reference_depth_hw) & (reference_depth_hw >= min_depth_m) \
        & (reference_depth_hw <= max_depth_m)
    kept_hw = in_range_hw & np.isfinite(depth_hw) & (depth_hw > 0)
    error_k = depth_hw[kept_hw].astype(np.float64) - reference_depth_hw[kept_hw]
    return DepthErrorSums(int(in_range_hw.sum()), int(kept_hw.sum()),
                          float(np.sum(np.abs(error_k) / reference_depth_hw[kept_hw])), float(np.sum(error_k ** 2)))


def evaluate_depths(pairs: Iterable[tuple[np.ndarray, np.ndarray]], min_depth_m: float = EVAL_MIN_DEPTH_M,
                    max_depth_m: float = EVAL_MAX_DEPTH_M) -> DepthMetrics:
    """Pixel-pooled metrics over (depth_hw, reference_depth_hw) pairs of equal size (metres, 0 = none)."""
    total = DepthErrorSums()
    for depth_hw, reference_depth_hw in pairs:
        total = total + depth_error_sums(depth_hw, reference_depth_hw, min_depth_m, max_depth_m)
    return total.metrics()
