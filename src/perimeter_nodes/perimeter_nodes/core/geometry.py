"""Rigid-body helpers. Quaternions are (x, y, z, w) as in geometry_msgs; poses are 4x4
`world_T_cam` matrices mapping camera coordinates to world coordinates (metres)."""
from __future__ import annotations

import numpy as np

from .errors import InputError

# Quaternions whose norm is this far from 1 are rejected rather than silently normalised.
QUATERNION_NORM_TOLERANCE = 1e-2


def quaternion_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> 3x3 rotation matrix.

    Raises InputError for NaN/inf or a norm farther than QUATERNION_NORM_TOLERANCE from 1.
    """
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(4)
    if not np.all(np.isfinite(q)):
        raise InputError(f'quaternion {q.tolist()} has NaN or inf components')
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InputError(f'quaternion {q.tolist()} has norm {norm:.4f}, expected 1: publish unit quaternions')
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(R_33: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix -> unit quaternion (x, y, z, w) with w >= 0."""
    R = np.asarray(R_33, dtype=np.float64)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def pose_matrix(R_33: np.ndarray, t_3: np.ndarray) -> np.ndarray:
    """Rotation and translation (metres) -> 4x4 homogeneous transform."""
    T = np.eye(4)
    T[:3, :3] = R_33
    T[:3, 3] = np.asarray(t_3, dtype=np.float64).reshape(3)
    return T


def pixels_to_camera(u_n: np.ndarray, v_n: np.ndarray, z_n: np.ndarray, intrinsics) -> np.ndarray:
    """(n, 3) camera-frame points (metres) of pixels (u = column, v = row) at depths z_n (metres)
    through the pinhole `intrinsics` (core.types.Intrinsics)."""
    z_n = np.asarray(z_n, dtype=np.float64)
    return np.column_stack([(u_n - intrinsics.cx) / intrinsics.fx * z_n, (v_n - intrinsics.cy) / intrinsics.fy * z_n,
                            z_n])


def pixel_rays(K_33: np.ndarray, world_T_cam: np.ndarray, rows_n: np.ndarray,
               cols_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(camera rays (3, n) with z = 1, the same rays rotated into the world) through the image
    points (rows_n, cols_n) in pixel coordinates (pixel centres at integers)."""
    pixels_3n = np.stack([np.asarray(cols_n, np.float64), np.asarray(rows_n, np.float64), np.ones(len(cols_n))])
    cam_3n = np.linalg.solve(K_33, pixels_3n)
    return cam_3n, world_T_cam[:3, :3] @ cam_3n


def spaced_viewpoints(viewpoints_n3: np.ndarray, spacing_m: float = 0.1) -> np.ndarray:
    """The first of the camera centres (n, 3) in each spacing_m cell of the floor, in their order:
    as many as the floor has cells, however long the stream."""
    _, first = np.unique(np.floor(viewpoints_n3[:, :2] / spacing_m).astype(np.int64), axis=0, return_index=True)
    return viewpoints_n3[np.sort(first)]
