"""Wall instances (clustered 2D points with a fitted line): merging, room orientation, snapping.

All coordinates are XY of `map` in metres; angles are radians of undirected line directions.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import ConfigError
from .lines import Line2, angle_between_rad, fit_line_trimmed, fit_line_with_angle

ORIENTATION_MODES = ('auto', 'manhattan', 'common_angles', 'free')


@dataclass(frozen=True)
class Wall:
    """One wall instance: its points (k, 2) and their least-squares line (derived geometry is
    computed once: a Wall is immutable)."""

    points_k2: np.ndarray
    line: Line2

    @cached_property
    def t_range_m(self) -> tuple[float, float]:
        """Extent of the points along the line direction (metres)."""
        t_k = self.line.project_m(self.points_k2)
        return float(t_k.min()), float(t_k.max())

    @property
    def length_m(self) -> float:
        lo, hi = self.t_range_m
        return hi - lo

    @property
    def median_2(self) -> np.ndarray:
        """Median point of the wall, projected on its line."""
        t_mid = float(np.median(self.line.project_m(self.points_k2)))
        return self.line.point_at(t_mid)

    @cached_property
    def endpoints_22(self) -> np.ndarray:
        lo, hi = self.t_range_m
        return np.stack([self.line.point_at(lo), self.line.point_at(hi)])

    def angle_sigma_rad(self) -> float:
        """Standard error of the fitted direction angle from the residual scatter."""
        residual_k = self.points_k2 @ self.line.normal_2 - self.line.offset_m
        t_k = self.line.project_m(self.points_k2)
        spread_m2 = float(np.sum((t_k - t_k.mean()) ** 2))
        if len(t_k) < 3 or spread_m2 <= 0:
            return float(np.pi / 4)
        return float(np.sqrt(np.sum(residual_k ** 2) / (len(t_k) - 2) / spread_m2))


def fit_wall(points_k2: np.ndarray, trim_m: float) -> Wall:
    return Wall(points_k2=points_k2, line=fit_line_trimmed(points_k2, trim_m))


def walls_from_labels(points_n2: np.ndarray, labels_n: np.ndarray, trim_m: float,
                      min_points: int = 3) -> list[Wall]:
    """One Wall per cluster label >= 0 with at least `min_points` points."""
    walls = []
    for label in np.unique(labels_n[labels_n >= 0]):
        members_k2 = points_n2[labels_n == label]
        if len(members_k2) >= min_points:
            walls.append(fit_wall(members_k2, trim_m))
    return walls


def line_error_m(a: Wall, b: Wall, quantile: float = 0.9) -> float:
    """Inter-cluster point-to-line error: the larger over the two walls of the `quantile` of the
    distances of one wall's points to the other wall's line. A high quantile rather than the mean
    keeps apart two walls that meet at a shallow angle (their far ends deviate)."""
    return float(max(np.quantile(b.line.distances_m(a.points_k2), quantile),
                     np.quantile(a.line.distances_m(b.points_k2), quantile)))


def overlap_m(a: Wall, b: Wall) -> float:
    """Length (metres) of the overlap of the two walls' extents along a's direction (< 0: gap)."""
    lo_a, hi_a = a.t_range_m
    t_b = a.line.project_m(b.points_k2)
    return float(min(hi_a, t_b.max()) - max(lo_a, t_b.min()))


def can_merge(a: Wall, b: Wall, theta_merge_rad: float, e_merge_m: float) -> bool:
    """The paper's merge test: normals within theta_merge and point-to-line error below e_merge."""
    return (angle_between_rad(a.line.angle_rad, b.line.angle_rad) < theta_merge_rad
            and line_error_m(a, b) < e_merge_m)


def merge(a: Wall, b: Wall, trim_m: float) -> Wall:
    return fit_wall(np.vstack([a.points_k2, b.points_k2]), trim_m)


def _resolve_overlap(a: Wall, b: Wall, theta_merge_rad: float, e_merge_m: float, shadow_m: float,
                     trim_m: float) -> Wall | None:
    """For a wall `a` and a smaller wall `b`: the wall replacing both, or None to keep both.
    They overlap when at least half of the shorter one lies alongside the other."""
    parallel = angle_between_rad(a.line.angle_rad, b.line.angle_rad) < theta_merge_rad
    if not parallel or overlap_m(a, b) < 0.5 * min(a.length_m, b.length_m):
        return None
    if line_error_m(a, b) < e_merge_m:
        return merge(a, b, trim_m)
    if float(np.median(a.line.distances_m(b.points_k2))) < shadow_m:
        return a
    return None


def merge_overlapping(walls: list[Wall], *, theta_merge_rad: float, e_merge_m: float,
                      shadow_m: float, trim_m: float) -> list[Wall]:
    """Resolve parallel walls whose extents overlap: within the merge test they are one wall
    seen twice (merged); farther apart but within `shadow_m` the smaller one is a face in front
    of the wall (furniture, a shelf) and is dropped."""
    walls = sorted(walls, key=lambda w: -len(w.points_k2))
    i = 0
    while i < len(walls):
        for j in range(i + 1, len(walls)):
            replacement = _resolve_overlap(walls[i], walls[j], theta_merge_rad, e_merge_m, shadow_m, trim_m)
            if replacement is not None:
                walls[i] = replacement
                del walls[j]
                break
        else:
            i += 1
    return walls


def _is_stub(wall: Wall, other: Wall, theta_merge_rad: float, touch_m: float, margin_m: float) -> bool:
    """`wall` crosses `other` at an angle and ends on it, away from its ends (a T junction)."""
    if angle_between_rad(wall.line.angle_rad, other.line.angle_rad) < theta_merge_rad:
        return False
    lo, hi = other.t_range_m
    for end_2 in wall.endpoints_22:
        t = float(other.line.project_m(end_2[None])[0])
        if other.line.distances_m(end_2[None])[0] < touch_m and lo + margin_m < t < hi - margin_m:
            return True
    return False


def drop_stubs(walls: list[Wall], *, theta_merge_rad: float, touch_m: float, margin_m: float) -> list[Wall]:
    """Walls that do not end in the middle of another wall. The walls of a simple room polygon
    meet at their ends; a short wall standing on the middle of one is a partition that the
    culling cut at d_cull, or the side of a piece of furniture."""
    return [w for w in walls
            if not any(_is_stub(w, o, theta_merge_rad, touch_m, margin_m) for o in walls if o is not w)]


def dominant_orientation_rad(walls: list[Wall], spread_rad: float = np.deg2rad(5.0)) -> float:
    """The room's dominant orthogonal pair, as an angle in [0, pi/2).

    Every wall votes with its point count for its angle modulo 90 degrees; the candidate with
    the most votes within `spread_rad` wins (walls at 45 degrees to it do not pull it), and is
    refined by the weighted circular mean of its supporters.
    """
    if not walls:
        raise ConfigError('no wall to estimate the room orientation from')
    angle_k = np.array([w.line.angle_rad for w in walls]) % (np.pi / 2)
    weight_k = np.array([len(w.points_k2) for w in walls], dtype=np.float64)

    def deviation_kc(candidates_c: np.ndarray) -> np.ndarray:
        d = np.abs(angle_k[:, None] - candidates_c[None, :]) % (np.pi / 2)
        return np.minimum(d, np.pi / 2 - d)

    score_c = (weight_k[:, None] * np.exp(-(deviation_kc(angle_k) / spread_rad) ** 2)).sum(axis=0)
    best = angle_k[int(np.argmax(score_c))]
    support = deviation_kc(np.array([best]))[:, 0] < 2 * spread_rad
    phasor = np.sum(weight_k[support] * np.exp(4j * angle_k[support]))
    return float((np.angle(phasor) / 4) % (np.pi / 2))


def _nearest_on_grid(angle_rad: float, base_rad: float, step_rad: float) -> float:
    k = np.round((angle_rad - base_rad) / step_rad)
    return float(base_rad + k * step_rad)


def snapped_angle_rad(wall: Wall, mode: str, base_rad: float, auto_snap_rad: tuple[float, float]) -> float:
    """Direction angle of a wall after snapping in `mode` (see ORIENTATION_MODES).

    manhattan: nearest of base + k*90 deg; common_angles: nearest of base + k*45 deg; free: the
    fitted angle. auto: the manhattan angle when the fitted angle is within 3 sigma of it, else
    the 45-degree angle under the same test, else the fitted angle; sigma is the standard error
    of the wall's fitted angle, and the tolerance is clipped to auto_snap_rad = (min, max): a
    long, straight wall snaps only when it truly is at a snapping angle, a short or noisy one
    more readily.
    """
    fitted = wall.line.angle_rad
    if mode == 'free':
        return fitted
    manhattan = _nearest_on_grid(fitted, base_rad, np.pi / 2)
    diagonal = _nearest_on_grid(fitted, base_rad, np.pi / 4)
    if mode == 'manhattan':
        return manhattan
    if mode == 'common_angles':
        return diagonal
    if mode != 'auto':
        raise ConfigError(f'unknown orientation mode {mode!r}; use one of {", ".join(ORIENTATION_MODES)}')
    tolerance = float(np.clip(3.0 * wall.angle_sigma_rad(), *auto_snap_rad))
    for candidate in (manhattan, diagonal):
        if angle_between_rad(fitted, candidate) <= tolerance:
            return candidate
    return fitted


def snap_walls(walls: list[Wall], *, mode: str, auto_snap_rad: tuple[float, float], trim_m: float) -> list[Wall]:
    """Walls with their direction snapped to the room's dominant orientation (offsets refitted);
    auto_snap_rad: (min, max) tolerance of the auto mode, see snapped_angle_rad."""
    if mode not in ORIENTATION_MODES:
        raise ConfigError(f'unknown orientation mode {mode!r}; use one of {", ".join(ORIENTATION_MODES)}')
    if mode == 'free':
        return list(walls)
    base = dominant_orientation_rad(walls)
    snapped = []
    for wall in walls:
        angle = snapped_angle_rad(wall, mode, base, auto_snap_rad)
        inliers = wall.line.distances_m(wall.points_k2) <= trim_m
        support_k2 = wall.points_k2[inliers] if inliers.sum() >= 2 else wall.points_k2
        snapped.append(Wall(points_k2=wall.points_k2, line=fit_line_with_angle(support_k2, angle)))
    return snapped
