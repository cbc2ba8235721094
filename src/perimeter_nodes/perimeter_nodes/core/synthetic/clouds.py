"""Synthetic wall point clouds of floor plans, like TSDF fusion of wall-segmented depth gives.

Points lie on the inner faces of the exterior walls (door and window openings left as gaps),
on both faces of interior partitions, and optionally on furniture faces standing against the
walls (clutter, which also hides the wall behind it). Gaussian noise and random vertical
cylinders of deleted points (parts never seen) complete the picture. `map` frame, z up, metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .rooms import FloorPlan

PARTITION_THICKNESS_M = 0.1
FURNITURE_WIDTH_RANGE_M = (0.8, 2.0)
FURNITURE_DEPTH_RANGE_M = (0.3, 0.7)
FURNITURE_HEIGHT_RANGE_M = (0.5, 1.1)
CYLINDER_RADIUS_RANGE_M = (0.2, 0.6)


@dataclass(frozen=True)
class RoomCloud:
    """A sampled wall cloud.

    points_n3: float64 (n, 3) points in `map`, metres. wall_ids_n: int (n,), the exterior edge
    (vertex i -> i+1 of plan.polygon_n2) a point lies on, -1 for partitions and clutter.
    normals_n3: unit surface normals (exterior walls: pointing into the room). plan: the source.
    """

    points_n3: np.ndarray
    wall_ids_n: np.ndarray
    normals_n3: np.ndarray
    plan: FloorPlan


@dataclass(frozen=True)
class _Face:
    """A vertical rectangle: from start_2 to end_2 in XY, z in [z_bottom, z_top], with a normal."""

    start_2: np.ndarray
    end_2: np.ndarray
    z_bottom_m: float
    z_top_m: float
    normal_2: np.ndarray
    wall_id: int

    @property
    def area_m2(self) -> float:
        return float(np.linalg.norm(self.end_2 - self.start_2) * (self.z_top_m - self.z_bottom_m))


@dataclass(frozen=True)
class _Hole:
    """A box of face coordinates (t along the face from start, z) with no points, on face `face`."""

    face: int
    t_lo_m: float
    t_hi_m: float
    z_lo_m: float
    z_hi_m: float


def _left_normal(start_2: np.ndarray, end_2: np.ndarray) -> np.ndarray:
    d = (end_2 - start_2) / np.linalg.norm(end_2 - start_2)
    return np.array([-d[1], d[0]])


def _exterior_faces(plan: FloorPlan) -> list[_Face]:
    n = len(plan.polygon_n2)
    return [_Face(plan.polygon_n2[i], plan.polygon_n2[(i + 1) % n], 0.0, plan.height_m,
                  _left_normal(plan.polygon_n2[i], plan.polygon_n2[(i + 1) % n]), i) for i in range(n)]


def _partition_faces(plan: FloorPlan) -> list[_Face]:
    faces = []
    for start_2, end_2 in plan.interior_walls_k22:
        if np.linalg.norm(end_2 - start_2) <= 0:
            continue
        normal_2 = _left_normal(start_2, end_2)
        for side in (1.0, -1.0):
            shift_2 = side * 0.5 * PARTITION_THICKNESS_M * normal_2
            faces.append(_Face(start_2 + shift_2, end_2 + shift_2, 0.0, plan.height_m, side * normal_2, -1))
    return faces


def _furniture(rng: np.random.Generator, walls: list[_Face], n_pieces: int) -> tuple[list[_Face], list[_Hole]]:
    """Boxes against random walls: front and side faces, and the wall they hide as holes."""
    faces, holes = [], []
    for _ in range(n_pieces):
        w = int(rng.integers(len(walls)))
        wall = walls[w]
        length_m = float(np.linalg.norm(wall.end_2 - wall.start_2))
        width_m = float(rng.uniform(*FURNITURE_WIDTH_RANGE_M))
        if width_m > length_m - 0.6:
            continue
        depth_m = float(rng.uniform(*FURNITURE_DEPTH_RANGE_M))
        height_m = float(rng.uniform(*FURNITURE_HEIGHT_RANGE_M))
        t0 = float(rng.uniform(0.3, length_m - 0.3 - width_m))
        direction_2 = (wall.end_2 - wall.start_2) / length_m
        a_2 = wall.start_2 + t0 * direction_2
        b_2 = a_2 + width_m * direction_2
        front_a_2, front_b_2 = a_2 + depth_m * wall.normal_2, b_2 + depth_m * wall.normal_2
        faces.append(_Face(front_a_2, front_b_2, 0.0, height_m, wall.normal_2, -1))
        faces.append(_Face(a_2, front_a_2, 0.0, height_m, -direction_2, -1))
        faces.append(_Face(b_2, front_b_2, 0.0, height_m, direction_2, -1))
        holes.append(_Hole(w, t0, t0 + width_m, 0.0, height_m))
    return faces, holes


def _sample_faces(rng: np.random.Generator, faces: list[_Face], holes: list[_Hole],
                  n_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform points on the faces outside the holes: (points_m3, face_m, normals_m3)."""
    area_f = np.array([f.area_m2 for f in faces])
    face_m = rng.choice(len(faces), size=n_points, p=area_f / area_f.sum())
    u_m, v_m = rng.random(n_points), rng.random(n_points)
    start_m2 = np.array([f.start_2 for f in faces])[face_m]
    end_m2 = np.array([f.end_2 for f in faces])[face_m]
    z_lo_f = np.array([f.z_bottom_m for f in faces])
    z_hi_f = np.array([f.z_top_m for f in faces])
    xy_m2 = start_m2 + u_m[:, None] * (end_m2 - start_m2)
    z_m = z_lo_f[face_m] + v_m * (z_hi_f - z_lo_f)[face_m]
    t_m = u_m * np.linalg.norm(end_m2 - start_m2, axis=1)
    keep = np.ones(n_points, dtype=bool)
    for hole in holes:
        keep &= ~((face_m == hole.face) & (t_m >= hole.t_lo_m) & (t_m <= hole.t_hi_m)
                  & (z_m >= hole.z_lo_m) & (z_m <= hole.z_hi_m))
    normals_m3 = np.zeros((n_points, 3))
    normals_m3[:, :2] = np.array([f.normal_2 for f in faces])[face_m]
    return np.column_stack([xy_m2, z_m])[keep], face_m[keep], normals_m3[keep]


def sample_room_cloud(plan: FloorPlan, rng: np.random.Generator, n_points: int = 100_000,
                      noise_m: float = 0.01, n_cylinder_deletions: int = 0, clutter: bool = False,
                      interior_walls: bool = True) -> RoomCloud:
    """Exactly `n_points` wall points of `plan`.

    noise_m: standard deviation of the isotropic Gaussian noise (metres). n_cylinder_deletions:
    vertical cylinders (radius 0.2-0.6 m) centred on random wall points whose points are removed.
    clutter: add 1-4 furniture boxes against the walls. interior_walls: sample the partitions.
    """
    if n_points <= 0 or noise_m < 0 or n_cylinder_deletions < 0:
        raise InputError(f'give n_points > 0, noise_m >= 0, n_cylinder_deletions >= 0 (got {n_points}, '
                         f'{noise_m}, {n_cylinder_deletions})')
    exterior = _exterior_faces(plan)
    faces = list(exterior)
    holes = [_Hole(o.edge_index, o.start_m, o.start_m + o.width_m, o.z_bottom_m, o.z_top_m) for o in plan.openings]
    if interior_walls:
        faces += _partition_faces(plan)
    if clutter:
        furniture_faces, hidden = _furniture(rng, exterior, int(rng.integers(1, 5)))
        faces += furniture_faces
        holes += hidden
    wall_id_f = np.array([f.wall_id for f in faces])

    cylinders_c3 = np.zeros((0, 3))
    if n_cylinder_deletions:
        centres_c3, _, _ = _sample_faces(rng, exterior, holes, 4 * n_cylinder_deletions)
        radius_c = rng.uniform(*CYLINDER_RADIUS_RANGE_M, size=len(centres_c3))
        cylinders_c3 = np.column_stack([centres_c3[:, :2], radius_c])[:n_cylinder_deletions]

    chunks_p, chunks_f, chunks_n, total = [], [], [], 0
    while total < n_points:
        points_m3, face_m, normals_m3 = _sample_faces(rng, faces, holes, 2 * n_points)
        for cx, cy, r in cylinders_c3:
            outside = np.hypot(points_m3[:, 0] - cx, points_m3[:, 1] - cy) > r
            points_m3, face_m, normals_m3 = points_m3[outside], face_m[outside], normals_m3[outside]
        if len(points_m3) == 0:
            raise InputError('the cylinder deletions and openings leave no wall surface: delete less')
        chunks_p.append(points_m3)
        chunks_f.append(face_m)
        chunks_n.append(normals_m3)
        total += len(points_m3)
    pick = rng.permutation(total)[:n_points]
    points_n3 = np.vstack(chunks_p)[pick]
    points_n3 += rng.normal(0.0, noise_m, size=points_n3.shape)
    return RoomCloud(points_n3=points_n3, wall_ids_n=wall_id_f[np.concatenate(chunks_f)[pick]],
                     normals_n3=np.vstack(chunks_n)[pick], plan=plan)
