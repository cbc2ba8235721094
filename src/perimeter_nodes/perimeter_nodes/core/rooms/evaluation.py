"""Scores of a room layout against the ground truth (XY of `map`, metres).

Rooms: each true room's best IoU with any predicted room, its mean; a true room is found when a
one-to-one (Hungarian) match on IoU gives it a predicted room with IoU at least FOUND_IOU.
Openings: a predicted opening matches a true one of the same kind when their midpoints are
within 0.3 m and their widths within 0.3 m (one-to-one); precision and recall per kind.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from shapely.geometry import Polygon

from .layout import OPENING_KINDS, RoomLayout

FOUND_IOU = 0.5
OPENING_MATCH_M = 0.3


@dataclass(frozen=True)
class OpeningTruth:
    """A true opening: kind, p0_2 -> p1_2 across it."""

    kind: str
    p0_2: np.ndarray
    p1_2: np.ndarray


@dataclass(frozen=True)
class LayoutMetrics:
    n_true_rooms: int
    n_rooms: int
    rooms_found: int
    mean_best_iou: float
    best_iou_per_room: tuple[float, ...]
    openings: dict = field(default_factory=dict)      # kind -> {'precision', 'recall', 'n_true', 'n_pred'}

    def as_dict(self) -> dict:
        return {'n_true_rooms': self.n_true_rooms, 'n_rooms': self.n_rooms, 'rooms_found': self.rooms_found,
                'mean_best_iou': self.mean_best_iou, 'best_iou_per_room': list(self.best_iou_per_room),
                'openings': self.openings}


def shape_iou(a: Polygon, b: Polygon) -> float:
    """Intersection over union of two shapely polygons (0 when apart)."""
    if not a.intersects(b):
        return 0.0
    inter = a.intersection(b).area
    return float(inter / (a.area + b.area - inter))


def valid_shape(polygon_n2: np.ndarray) -> Polygon:
    """The polygon as a shapely shape, repaired (buffer 0) where it is not valid."""
    shape = Polygon(polygon_n2)
    return shape if shape.is_valid else shape.buffer(0)


def score_layout(layout: RoomLayout, true_rooms: list[np.ndarray], true_openings: list[OpeningTruth]) -> LayoutMetrics:
    """Room and opening scores of `layout` against true room polygons and openings."""
    truth = [valid_shape(p) for p in true_rooms]
    pred = [valid_shape(r.polygon_n2) for r in layout.rooms]
    iou_tp = np.array([[shape_iou(t, p) for p in pred] for t in truth]).reshape(len(truth), len(pred))
    best = iou_tp.max(axis=1) if len(pred) else np.zeros(len(truth))
    found = 0
    if len(pred) and len(truth):
        rows, cols = linear_sum_assignment(-iou_tp)
        found = int((iou_tp[rows, cols] >= FOUND_IOU).sum())
    scores = {}
    for kind in OPENING_KINDS:
        t = [o for o in true_openings if o.kind == kind]
        p = [o for o in layout.openings if o.kind == kind]
        matched = 0
        if t and p:
            cost = np.full((len(t), len(p)), 1e6)
            for i, a in enumerate(t):
                mid_a, w_a = (a.p0_2 + a.p1_2) / 2, float(np.linalg.norm(a.p1_2 - a.p0_2))
                for j, b in enumerate(p):
                    gap = float(np.linalg.norm(mid_a - b.midpoint_2))
                    if gap <= OPENING_MATCH_M and abs(w_a - b.width_m) <= OPENING_MATCH_M:
                        cost[i, j] = gap
            rows, cols = linear_sum_assignment(cost)
            matched = int((cost[rows, cols] < 1e6).sum())
        scores[kind] = {'n_true': len(t), 'n_pred': len(p),
                        'precision': matched / len(p) if p else float(not t),
                        'recall': matched / len(t) if t else 1.0}
    return LayoutMetrics(len(truth), len(pred), found, float(best.mean()) if len(truth) else 0.0,
                         tuple(float(b) for b in best), scores)
