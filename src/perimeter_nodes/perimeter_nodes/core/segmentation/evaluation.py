"""Wall segmentation scores (the paper's wall IoU and wall F1) and the geometric reference labels.

Scores are accumulated over all evaluated pixels of all frames (dataset-level counts, not a mean of
per-frame scores). Pixels outside the reference's valid mask are not scored.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import InputError
from ..fusion.floor_scan import FloorScanConfig, scan_from_labels, within_layout
from ..geometry import pixel_rays
from ..types import LABEL_FLOOR, LABEL_WALL, Intrinsics
from .geometric import GeometricSegConfig, GeometricSegmenter, world_normals

IGNORE_LABEL = 255                  # reference pixels that are not scored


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
        return dataclasses.asdict(self)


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


@dataclass(frozen=True)
class ContactScores:
    """The wall/floor contact as the floor scan reads it (core.fusion.floor_scan.scan_from_labels),
    every column: recall, the share of the reference's contacts that the prediction has within
    tolerance_px rows; median_error_px over the columns where both have one; false_rate, the share
    of the predicted contacts in columns where the reference's floor ends on something that is not
    wall (furniture read as wall: a wall reading where there is none); n_reference contacts."""

    recall: float
    median_error_px: float
    false_rate: float
    tolerance_px: float
    n_reference: int

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class ContactScorer:
    """Accumulates ContactScores over frames of exact reference labels (synthetic). A reference
    made from sensor depth has few contacts to score: the pixels next to the contact are left
    unlabelled (their normals mix the wall's and the floor's) and short-range sensors miss far
    wall feet."""

    def __init__(self, tolerance_px: float = 2.0) -> None:
        self.tolerance_px = tolerance_px
        self.scan_config = FloorScanConfig(column_stride_px=1)
        self.errors_px: list[np.ndarray] = []
        self.n_reference = self.n_predicted = self.n_predicted_off_wall = 0

    def _rows(self, labels_hw: np.ndarray, layout_floor_hw: np.ndarray | None,
              camera: tuple[np.ndarray, np.ndarray, float] | None) -> tuple[np.ndarray, np.ndarray]:
        K_33, world_T_cam, floor_z_m = camera if camera is not None else (np.eye(3), np.eye(4), 0.0)
        scan = scan_from_labels(labels_hw, K_33, world_T_cam, self.scan_config, layout_floor_hw)
        return (np.where(within_layout(scan, floor_z_m, self.scan_config), scan.floor_wall_row_n, np.nan),
                scan.floor_free_row_n)

    def add(self, predicted_hw: np.ndarray, reference_hw: np.ndarray, predicted_layout_hw: np.ndarray | None = None,
            reference_layout_hw: np.ndarray | None = None,
            camera: tuple[np.ndarray, np.ndarray, float] | None = None) -> None:
        """One frame's labels (H, W); with the layouts (H, W) bool and the camera (K_33,
        world_T_cam, floor_z_m) the layouts need, the contacts the floor scan reads from them (the
        empty room's, furniture looked through: `floor_scan.layout_range_limit`)."""
        if predicted_hw.shape != reference_hw.shape:
            raise InputError(f'predicted labels {predicted_hw.shape} and reference {reference_hw.shape} differ in size')
        if camera is None and (predicted_layout_hw is not None or reference_layout_hw is not None):
            raise InputError('a layout is read on the floor plane: pass camera=(K_33, world_T_cam, floor_z_m) with it')
        predicted_n, _ = self._rows(predicted_hw, predicted_layout_hw, camera)
        reference_n, reference_free_n = self._rows(reference_hw, reference_layout_hw, camera)
        has_reference_n = np.isfinite(reference_n)
        self.n_reference += int(has_reference_n.sum())
        both_n = has_reference_n & np.isfinite(predicted_n)
        self.errors_px.append(np.abs(predicted_n[both_n] - reference_n[both_n]))
        off_wall_n = ~has_reference_n & np.isfinite(reference_free_n)
        self.n_predicted_off_wall += int((np.isfinite(predicted_n) & off_wall_n).sum())
        self.n_predicted += int(np.isfinite(predicted_n).sum())

    def scores(self) -> ContactScores:
        errors_px = np.concatenate(self.errors_px) if self.errors_px else np.zeros(0)
        return ContactScores(recall=float((errors_px <= self.tolerance_px).sum() / max(self.n_reference, 1)),
                             median_error_px=float(np.median(errors_px)) if len(errors_px) else float('nan'),
                             false_rate=self.n_predicted_off_wall / max(self.n_predicted, 1),
                             tolerance_px=self.tolerance_px, n_reference=self.n_reference)


@dataclass(frozen=True)
class RangeContactScores:
    """The wall/floor contacts of predicted labels on real frames, checked against sensor depth:
    each contact the floor scan reads is a range (its pixel's ray meets the floor plane at the foot
    of the wall); within_tolerance is the share of those ranges within `tolerance` (relative) of the
    depth the sensor measured on the wall just above the contact; median_error the median relative
    error; contacts_per_frame the contacts read per frame (coverage: of the image's columns, how many
    gave a reading) and n_checked those with sensor depth to check."""

    within_tolerance: float
    median_error: float
    contacts_per_frame: float
    tolerance: float
    n_checked: int

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class RangeContactScorer:
    """Accumulates RangeContactScores over real frames with sensor depth (metres, 0 where none),
    the floor at floor_z_m in the frames' world (reference_floor_z). The depth is read in a 3x3
    window whose bottom row is the wall pixel above the contact (its median), so that neither the
    floor's depth below the contact nor one missing pixel decides."""

    def __init__(self, floor_z_m: float, tolerance: float = 0.1) -> None:
        if not np.isfinite(floor_z_m):
            raise InputError(f'floor height {floor_z_m} is not finite')
        self.floor_z_m, self.tolerance = float(floor_z_m), tolerance
        self.errors: list[np.ndarray] = []
        self.n_frames = self.n_contacts = 0

    def add(self, predicted_hw: np.ndarray, depth_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray,
            layout_floor_hw: np.ndarray | None = None) -> None:
        if predicted_hw.shape != depth_hw.shape:
            raise InputError(f'predicted labels {predicted_hw.shape} and depth {depth_hw.shape} differ in size')
        config = FloorScanConfig(column_stride_px=1)
        scan = scan_from_labels(predicted_hw, K_33, world_T_cam, config, layout_floor_hw)
        wall_row_n = np.where(within_layout(scan, self.floor_z_m, config), scan.floor_wall_row_n, np.nan)
        has_n = np.isfinite(wall_row_n)
        rows_n, cols_n = wall_row_n[has_n], scan.cols_n[has_n].astype(np.float64)
        self.n_frames += 1
        self.n_contacts += len(rows_n)
        _, world_3n = pixel_rays(K_33, world_T_cam, rows_n, cols_n)
        down_n = world_3n[2] < -1e-6
        # the camera ray has z = 1, so the ray parameter at the floor is the foot's depth
        range_n = (self.floor_z_m - world_T_cam[2, 3]) / np.where(down_n, world_3n[2], -1.0)
        h, w = depth_hw.shape
        errors = []
        for row, col, depth_m in zip(rows_n[down_n], cols_n[down_n], range_n[down_n]):
            bottom, c = int(row - 1.5), int(col)        # the wall pixel above the contact's pixel edge
            window = depth_hw[max(bottom - 2, 0):max(bottom + 1, 0), max(c - 1, 0):min(c + 2, w)]
            window = window[window > 0]
            if depth_m > 0 and len(window):
                errors.append(abs(float(np.median(window)) - depth_m) / depth_m)
        self.errors.append(np.asarray(errors))

    def scores(self) -> RangeContactScores:
        """The scores so far; within_tolerance and median_error are NaN where no contact had sensor
        depth to check it (labels that read no wall/floor contact, n_checked 0)."""
        if self.n_frames == 0:
            raise InputError('no frames were added: add() frames with sensor depth before scores()')
        errors = np.concatenate(self.errors)
        checked = len(errors) > 0
        return RangeContactScores(within_tolerance=float((errors <= self.tolerance).mean()) if checked else np.nan,
                                  median_error=float(np.median(errors)) if checked else np.nan,
                                  contacts_per_frame=self.n_contacts / self.n_frames,
                                  tolerance=self.tolerance, n_checked=len(errors))


def reference_floor_z(labels_nhw: np.ndarray, depth_nhw: np.ndarray, K_n33: np.ndarray,
                      world_T_cam_n44: np.ndarray) -> float:
    """The floor height (m, world z) of real frames: the median z of the pixels their reference
    labels call floor, back-projected with their sensor depth (metres, 0 where none)."""
    heights = []
    for labels_hw, depth_hw, K_33, world_T_cam in zip(labels_nhw, depth_nhw, K_n33, world_T_cam_n44):
        rows_n, cols_n = np.nonzero((labels_hw == LABEL_FLOOR) & (depth_hw > 0))
        if len(rows_n):
            _, world_3n = pixel_rays(K_33, world_T_cam, rows_n, cols_n)
            heights.append(world_T_cam[2, 3] + world_3n[2] * depth_hw[rows_n, cols_n])
    if not heights:
        raise InputError('no floor pixel with depth in the reference: the floor height cannot be measured')
    return float(np.median(np.concatenate(heights)))


@dataclass(frozen=True)
class GeometricReferenceConfig:
    """How reference (and pseudo-) labels are made from sensor depth. The raw depth of real sensors
    (Kinect, HoloLens) is quantised and noisy, so the labeller runs on a cleaner copy: resized to
    `width_px` columns (nearest neighbour), smoothed by a Gaussian of `smoothing_sigma_px` over the
    valid pixels, with normals from finite differences over `normal_step_px`. Only pixels where the
    geometry is decisive are scored: a valid normal that is vertical (|n_z| < vertical_max_abs_nz) or
    horizontal (|n_z| > horizontal_min_abs_nz)."""

    width_px: int = 320
    smoothing_sigma_px: float = 1.5
    normal_step_px: int = 4
    vertical_max_abs_nz: float = 0.26
    horizontal_min_abs_nz: float = 0.9

    def segmenter(self) -> GeometricSegmenter:
        """A fresh labeller with this configuration (feed it one capture's frames in order)."""
        return GeometricSegmenter(GeometricSegConfig(vertical_max_abs_nz=self.vertical_max_abs_nz,
                                                     horizontal_min_abs_nz=self.horizontal_min_abs_nz,
                                                     normal_step_px=self.normal_step_px))


def smooth_depth(depth_hw: np.ndarray, sigma_px: float) -> np.ndarray:
    """(H, W) float32 metres (0 = none) -> Gaussian-smoothed over valid pixels; holes stay 0."""
    valid_hw = (depth_hw > 0).astype(np.float32)
    weighted_hw = cv2.GaussianBlur(depth_hw.astype(np.float32) * valid_hw, (0, 0), sigma_px)
    weight_hw = cv2.GaussianBlur(valid_hw, (0, 0), sigma_px)
    smoothed_hw = weighted_hw / np.maximum(weight_hw, 1e-6)
    return np.where((weight_hw > 0.5) & (depth_hw > 0), smoothed_hw, 0.0).astype(np.float32)


def geometric_reference(segmenter: GeometricSegmenter, depth_hw: np.ndarray, K_33: np.ndarray,
                        world_T_cam: np.ndarray,
                        config: GeometricReferenceConfig = GeometricReferenceConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Geometric labels of a depth frame and the pixels where they are decisive.

    Args:
        segmenter: `config.segmenter()`, fed one capture's frames in order (it tracks floor/ceiling heights).
        depth_hw: (H, W) float32 metres, 0 = no measurement. K_33: its intrinsics; world_T_cam: 4x4 z-up pose.
    Returns:
        labels_hw (H, W) uint8 and valid_hw (H, W) bool, at the input resolution (nearest-neighbour
        upsampled from the `config.width_px` working resolution).
    """
    h, w = depth_hw.shape
    work_w = min(w, config.width_px)
    work_h = max(1, round(h * work_w / w))
    work_K = Intrinsics.from_K(K_33, w, h).scaled(work_w, work_h).K_33
    work_depth_hw = smooth_depth(cv2.resize(depth_hw.astype(np.float32), (work_w, work_h),
                                            interpolation=cv2.INTER_NEAREST), config.smoothing_sigma_px)
    labels_hw = segmenter.segment(work_depth_hw, work_K, world_T_cam)
    c = segmenter.config
    normals_hw3, _, valid_hw = world_normals(work_depth_hw, work_K, world_T_cam, c.normal_step_px, c.max_depth_jump)
    abs_nz_hw = np.abs(normals_hw3[..., 2])
    valid_hw &= (abs_nz_hw < config.vertical_max_abs_nz) | (abs_nz_hw > config.horizontal_min_abs_nz)
    if (work_h, work_w) != (h, w):
        labels_hw = cv2.resize(labels_hw, (w, h), interpolation=cv2.INTER_NEAREST)
        valid_hw = cv2.resize(valid_hw.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    return labels_hw, valid_hw
