"""2D lines in the XY plane of `map`: least-squares fits, distances, intersections.

A line is the set {p : normal . p = offset} with a unit normal; its direction is the normal
rotated by -90 degrees, so angles are those of the direction, in radians.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Line2:
    """Infinite 2D line `normal_2 . p = offset_m` (unit normal, metres)."""

    normal_2: np.ndarray
    offset_m: float

    @property
    def direction_2(self) -> np.ndarray:
        return np.array([self.normal_2[1], -self.normal_2[0]])

    @property
    def angle_rad(self) -> float:
        """Direction angle folded into [0, pi)."""
        d = self.direction_2
        return float(np.arctan2(d[1], d[0]) % np.pi)

    def distances_m(self, points_n2: np.ndarray) -> np.ndarray:
        """Unsigned point-to-line distances in metres."""
        return np.abs(points_n2 @ self.normal_2 - self.offset_m)

    def project_m(self, points_n2: np.ndarray) -> np.ndarray:
        """Coordinates (metres) of the points along the line direction."""
        return points_n2 @ self.direction_2

    def point_at(self, t_m: float) -> np.ndarray:
        """The point of the line at coordinate t_m along its direction."""
        return self.offset_m * self.normal_2 + t_m * self.direction_2


def line_through(a_2: np.ndarray, b_2: np.ndarray) -> Line2:
    """The line through two points (metres), its direction from a_2 to b_2 (normal to its left)."""
    direction_2 = (b_2 - a_2) / max(float(np.linalg.norm(b_2 - a_2)), 1e-12)
    normal_2 = np.array([-direction_2[1], direction_2[0]])
    return Line2(normal_2=normal_2, offset_m=float(normal_2 @ a_2))


def fit_line(points_n2: np.ndarray) -> Line2:
    """Total least-squares line through >= 2 points (principal axis of their scatter)."""
    centroid_2 = points_n2.mean(axis=0)
    _, _, vt_22 = np.linalg.svd(points_n2 - centroid_2, full_matrices=False)
    normal_2 = vt_22[-1]
    return Line2(normal_2=normal_2, offset_m=float(normal_2 @ centroid_2))


def fit_line_with_angle(points_n2: np.ndarray, angle_rad: float) -> Line2:
    """Least-squares line of a fixed direction angle: only the offset is estimated."""
    normal_2 = np.array([-np.sin(angle_rad), np.cos(angle_rad)])
    return Line2(normal_2=normal_2, offset_m=float(np.mean(points_n2 @ normal_2)))


def fit_line_trimmed(points_n2: np.ndarray, trim_m: float, n_rounds: int = 2) -> Line2:
    """Least-squares line refitted on the points within `trim_m` of the previous fit, so that a
    few points off the wall (a furniture face, a stub of a partition) do not tilt it."""
    line = fit_line(points_n2)
    for _ in range(n_rounds):
        inliers = line.distances_m(points_n2) <= trim_m
        if inliers.sum() < 2:
            break
        line = fit_line(points_n2[inliers])
    return line


def angle_between_rad(a_rad: float, b_rad: float) -> float:
    """Unsigned angle between two undirected line directions, in [0, pi/2]."""
    d = abs(a_rad - b_rad) % np.pi
    return float(min(d, np.pi - d))


def intersect(a: Line2, b: Line2) -> np.ndarray | None:
    """Intersection point of two lines, or None when they are (numerically) parallel."""
    m_22 = np.stack([a.normal_2, b.normal_2])
    det = float(np.linalg.det(m_22))
    if abs(det) < 1e-9:
        return None
    return np.linalg.solve(m_22, np.array([a.offset_m, b.offset_m]))
