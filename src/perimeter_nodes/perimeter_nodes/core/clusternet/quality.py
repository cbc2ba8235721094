"""Clustering quality against the synthetic ground truth: per-wall dominant-cluster purity and merges.

For each ground-truth exterior wall w with at least `min_wall_points` points in the cloud, its
dominant cluster c_w is the label >= 0 most frequent among w's points (none: the wall is missed).
purity(w) = share of c_w's points that lie on w (points of partitions, clutter and other walls
count against it); coverage(w) = share of w's points in c_w; w is merged when c_w is also the
dominant cluster of another wall. Missed walls count as purity 0, coverage 0, not merged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClusteringQuality:
    """Means over walls (each wall counts once): purity, coverage, merged and missed fractions."""

    n_walls: int
    purity: float
    coverage: float
    merged_fraction: float
    missed_fraction: float


@dataclass(frozen=True)
class _WallScores:
    purity_w: np.ndarray
    coverage_w: np.ndarray
    merged_w: np.ndarray
    missed_w: np.ndarray


def _wall_scores(labels_n: np.ndarray, wall_ids_n: np.ndarray, min_wall_points: int) -> _WallScores:
    walls, counts = np.unique(wall_ids_n[wall_ids_n >= 0], return_counts=True)
    walls = walls[counts >= min_wall_points]
    dominant_w = np.full(len(walls), -1, dtype=np.int64)
    purity_w, coverage_w = np.zeros(len(walls)), np.zeros(len(walls))
    for i, wall in enumerate(walls):
        on_wall = wall_ids_n == wall
        clustered_k = labels_n[on_wall & (labels_n >= 0)]
        if len(clustered_k) == 0:
            continue
        dominant_w[i] = np.bincount(clustered_k).argmax()
        in_cluster = labels_n == dominant_w[i]
        purity_w[i] = np.count_nonzero(in_cluster & on_wall) / np.count_nonzero(in_cluster)
        coverage_w[i] = np.count_nonzero(in_cluster & on_wall) / np.count_nonzero(on_wall)
    found = dominant_w >= 0
    _, inverse_w, shared_w = np.unique(dominant_w, return_inverse=True, return_counts=True)
    merged_w = found & (shared_w[inverse_w] > 1)
    return _WallScores(purity_w, coverage_w, merged_w, ~found)


def clustering_quality(labels_clouds: list[np.ndarray], wall_ids_clouds: list[np.ndarray],
                       min_wall_points: int = 20) -> ClusteringQuality:
    """Quality of the labels (n,) of each cloud against its wall ids (n,) (-1: no exterior wall)."""
    scores = [_wall_scores(np.asarray(labels_n), np.asarray(ids_n), min_wall_points)
              for labels_n, ids_n in zip(labels_clouds, wall_ids_clouds)]
    purity_w = np.concatenate([s.purity_w for s in scores])
    if len(purity_w) == 0:
        return ClusteringQuality(0, float('nan'), float('nan'), float('nan'), float('nan'))
    return ClusteringQuality(n_walls=len(purity_w), purity=float(purity_w.mean()),
                             coverage=float(np.concatenate([s.coverage_w for s in scores]).mean()),
                             merged_fraction=float(np.concatenate([s.merged_w for s in scores]).mean()),
                             missed_fraction=float(np.concatenate([s.missed_w for s in scores]).mean()))
