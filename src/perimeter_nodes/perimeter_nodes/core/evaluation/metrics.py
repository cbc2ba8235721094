"""Accuracy of a predicted room polygon against the ground truth (XY of `map`, metres).

The paper's three metrics (2D IoU, corner error, spurious corners) plus corner precision,
recall and F1 under one-to-one (Hungarian) matching, and the angle error of matched walls.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import linear_sum_assignment
from shapely.geometry import Polygon

from ..errors import InputError

MATCH_RADII_M = (0.3, 0.5)
WALL_MATCH_M = 0.5


@dataclass(frozen=True)
class PolygonMetrics:
    """iou: area of intersection / union. corner_error_m: mean distance from each GT corner to
    the nearest predicted corner. spurious_corners: max(0, (n_pred - n_gt) / n_gt).
    precision/recall/f1 at 0.3 and 0.5 m: one-to-one corner matches within that radius.
    angle_error_deg: mean angle between matched walls (NaN when no wall matches)."""

    iou: float
    corner_error_m: float
    spurious_corners: float
    precision_03: float
    recall_03: float
    f1_03: float
    precision_05: float
    recall_05: float
    f1_05: float
    angle_error_deg: float

    def as_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


def _as_polygon_n2(polygon_n2: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(polygon_n2, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3 or not np.isfinite(arr).all():
        raise InputError(f'{what} polygon must be a finite (n >= 3, 2) array of metres, got shape {arr.shape}')
    return arr


def _shape(polygon_n2: np.ndarray, what: str) -> Polygon:
    shape = Polygon(polygon_n2)
    if not shape.is_valid or shape.area <= 0:
        raise InputError(f'{what} polygon is self-intersecting or has no area: give a simple polygon')
    return shape


def polygon_iou(pred_n2: np.ndarray, gt_n2: np.ndarray) -> float:
    pred, gt = _shape(pred_n2, 'predicted'), _shape(gt_n2, 'ground-truth')
    union = pred.union(gt).area
    return float(pred.intersection(gt).area / union) if union > 0 else 0.0


def corner_matches(pred_n2: np.ndarray, gt_n2: np.ndarray, radius_m: float) -> list[tuple[int, int]]:
    """One-to-one (pred, gt) corner pairs of minimal total distance, kept within radius_m."""
    dist_pg = np.linalg.norm(pred_n2[:, None, :] - gt_n2[None, :, :], axis=2)
    # Pairs beyond the radius cost the same large amount, so they never displace a valid match.
    rows, cols = linear_sum_assignment(np.where(dist_pg <= radius_m, dist_pg, 1e6))
    return [(int(r), int(c)) for r, c in zip(rows, cols) if dist_pg[r, c] <= radius_m]


def _edges_e22(polygon_n2: np.ndarray) -> np.ndarray:
    return np.stack([polygon_n2, np.roll(polygon_n2, -1, axis=0)], axis=1)


def _orient_ccw(polygon_n2: np.ndarray) -> np.ndarray:
    return polygon_n2 if Polygon(polygon_n2).exterior.is_ccw else polygon_n2[::-1]


def wall_angle_error_deg(pred_n2: np.ndarray, gt_n2: np.ndarray, max_cost_m: float = WALL_MATCH_M) -> float:
    """Mean undirected angle (degrees) between GT walls and their matched predicted walls.

    Walls (edges of the counter-clockwise polygons) are matched one-to-one by the mean distance
    of their corresponding endpoints, kept when it is at most max_cost_m.
    """
    pred_e22, gt_e22 = _edges_e22(_orient_ccw(pred_n2)), _edges_e22(_orient_ccw(gt_n2))
    cost_pg = 0.5 * (np.linalg.norm(pred_e22[:, None, 0] - gt_e22[None, :, 0], axis=2)
                     + np.linalg.norm(pred_e22[:, None, 1] - gt_e22[None, :, 1], axis=2))
    rows, cols = linear_sum_assignment(np.where(cost_pg <= max_cost_m, cost_pg, 1e6))
    errors = []
    for r, c in zip(rows, cols):
        if cost_pg[r, c] > max_cost_m:
            continue
        dp, dg = pred_e22[r, 1] - pred_e22[r, 0], gt_e22[c, 1] - gt_e22[c, 0]
        diff = abs(np.arctan2(dp[1], dp[0]) - np.arctan2(dg[1], dg[0])) % np.pi
        errors.append(np.degrees(min(diff, np.pi - diff)))
    return float(np.mean(errors)) if errors else float('nan')


def _prf(n_matches: int, n_pred: int, n_gt: int) -> tuple[float, float, float]:
    precision = n_matches / n_pred
    recall = n_matches / n_gt
    f1 = 2 * precision * recall / (precision + recall) if n_matches else 0.0
    return precision, recall, f1


def evaluate_polygon(pred_n2: np.ndarray, gt_n2: np.ndarray) -> PolygonMetrics:
    """All metrics of a predicted polygon (n, 2) against a ground-truth polygon (m, 2), metres."""
    pred_n2, gt_n2 = _as_polygon_n2(pred_n2, 'predicted'), _as_polygon_n2(gt_n2, 'ground-truth')
    dist_pg = np.linalg.norm(pred_n2[:, None, :] - gt_n2[None, :, :], axis=2)
    prf = {r: _prf(len(corner_matches(pred_n2, gt_n2, r)), len(pred_n2), len(gt_n2)) for r in MATCH_RADII_M}
    return PolygonMetrics(
        iou=polygon_iou(pred_n2, gt_n2),
        corner_error_m=float(dist_pg.min(axis=0).mean()),
        spurious_corners=max(0.0, (len(pred_n2) - len(gt_n2)) / len(gt_n2)),
        precision_03=prf[0.3][0], recall_03=prf[0.3][1], f1_03=prf[0.3][2],
        precision_05=prf[0.5][0], recall_05=prf[0.5][1], f1_05=prf[0.5][2],
        angle_error_deg=wall_angle_error_deg(pred_n2, gt_n2))


def mean_metrics(metrics: list[PolygonMetrics]) -> dict[str, float]:
    """Field-wise mean of a list of metrics (NaN angle errors skipped); empty list -> NaNs."""
    names = [f.name for f in fields(PolygonMetrics)]
    if not metrics:
        return {name: float('nan') for name in names}
    values_mf = np.array([[getattr(m, name) for name in names] for m in metrics], dtype=np.float64)
    with np.errstate(all='ignore'):
        column_means = [float(np.nanmean(col)) if np.isfinite(col).any() else float('nan') for col in values_mf.T]
    return dict(zip(names, column_means))
