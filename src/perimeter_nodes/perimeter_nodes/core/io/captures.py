"""Readers of recorded RGB-D captures on disk, yielding `PosedFrame`s in a z-up world.

Supported layouts (`fmt`):

- ``'hololens'``: DeepVideoMVS HoloLens export: ``color/NNNNN.jpg``, ``depth/NNNNN.png`` (uint16 mm,
  0 = none), ``K.txt`` (3x3), ``poses.txt`` (one flattened 4x4 camera-to-world row per frame, in frame
  order). The world is y-up; it is rotated to z-up by (x, y, z) -> (x, -z, y).
- ``'7scenes'``: Microsoft 7-Scenes: ``frame-NNNNNN.color.jpg``, ``frame-NNNNNN.depth.png`` (uint16 mm,
  0 and 65535 = invalid), ``frame-NNNNNN.pose.txt`` (4x4 camera-to-world), ``camera-intrinsics.txt``
  (3x3, the depth camera's) and ``gravity-direction.txt`` (gravity in the world frame); the world is
  rotated so that gravity points along -z (smallest rotation that does so). 7-Scenes ships no colour
  calibration: its poses and intrinsics are the depth camera's, and the Kinect v1 colour camera sits
  2.6 cm beside it with a wider field of view. The reader uses the values the 7-Scenes literature
  uses (colour focal 525 px, the LIRIS Kinect depth-to-colour extrinsics, `SEVEN_SCENES_COLOUR_K_33`,
  `SEVEN_SCENES_COLOUR_T_DEPTH_44`): the colour image is kept as captured, the depth is re-projected
  into the colour camera (nearest surface wins) and the pose is the colour camera's.
- ``'scannet'``: ScanNet export: ``color/N.jpg``, ``depth/N.png`` (uint16 mm), ``pose/N.txt`` (4x4
  camera-to-world, frames whose pose is not finite are skipped), ``intrinsic/intrinsic_color.txt`` and
  ``intrinsic/intrinsic_depth.txt`` (4x4). Colour is resized to the depth resolution and the frame
  carries the depth intrinsics. The ScanNet world is already z-up and is kept.

Every format lacks timestamps, so `stamp_ns` is synthesised at 30 Hz from the frame number in the
file name (7-Scenes frame 000003 -> 100 ms).
"""
from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..types import Intrinsics, PosedFrame

FORMATS = ('hololens', '7scenes', 'scannet')
# Bumped whenever a reader yields different images, depth or poses for the same folder, so that caches
# derived from the frames (pseudo-labels) are rebuilt. 2: 7-Scenes depth re-projected into the colour camera.
READER_VERSION = 2
SYNTHETIC_RATE_HZ = 30.0

# The Kinect v1 colour camera of 7-Scenes at 640x480: intrinsics, and the rigid transform taking depth-camera
# points (metres, optical frame) to colour-camera points, from the LIRIS Kinect calibration
# (projet.liris.cnrs.fr/voir/activities-dataset/kinect-calibration.html), as the 7-Scenes literature uses them.
SEVEN_SCENES_COLOUR_K_33 = np.array([[525.0, 0.0, 320.0], [0.0, 525.0, 240.0], [0.0, 0.0, 1.0]])
SEVEN_SCENES_COLOUR_T_DEPTH_44 = np.array([
    [9.9996518012567637e-01, 2.6765126468950343e-03, -7.9041012313000904e-03, -2.5558943178152542e-02],
    [-2.7409311281316700e-03, 9.9996302803027592e-01, -8.1504520778013286e-03, 1.0109636268061706e-04],
    [7.8819942130445332e-03, 8.1718328771890631e-03, 9.9993554558014031e-01, 2.0318321729487039e-03],
    [0.0, 0.0, 0.0, 1.0]])

# Rotation taking the HoloLens y-up world to the z-up `map`: (x, y, z) -> (x, -z, y).
ZUP_R_YUP_33 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def iter_capture(fmt: str, folder: str | Path, stride: int = 1) -> Iterator[PosedFrame]:
    """Yield the frames of a capture folder in frame order, every `stride`-th one.

    Args:
        fmt: one of ``'hololens'``, ``'7scenes'``, ``'scannet'`` (see the module docstring).
        folder: the capture's root folder.
        stride: keep frames 0, stride, 2 * stride, ... of the sorted sequence (>= 1).

    Yields:
        PosedFrame with rgb_hw3 uint8 RGB, depth_hw float32 metres (0 = invalid), intrinsics of the
        yielded image, world_T_cam 4x4 float64 camera-optical -> z-up world, stamp_ns at 30 Hz.

    Raises:
        InputError: unknown format, missing folder/files, or unreadable/inconsistent content.
    """
    if fmt not in FORMATS:
        raise InputError(f'unknown capture format {fmt!r}: use one of {", ".join(FORMATS)}')
    if int(stride) < 1:
        raise InputError(f'stride must be >= 1, got {stride}')
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f'capture folder {root} does not exist: pass the folder that holds the {fmt} frames')
    readers = {'hololens': _iter_hololens, '7scenes': _iter_7scenes, 'scannet': _iter_scannet}
    return readers[fmt](root, int(stride))


def _stamp_ns(frame_number: int) -> int:
    return int(round(frame_number * 1e9 / SYNTHETIC_RATE_HZ))


def _frame_number(path: Path) -> int:
    match = re.search(r'(\d+)', path.name)
    if match is None:
        raise InputError(f'cannot read a frame number from file name {path}: expected digits in the name')
    return int(match.group(1))


def _sorted_by_number(paths: list[Path]) -> list[Path]:
    return sorted(paths, key=_frame_number)


def _read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f'cannot read colour image {path}: the file is missing or not an image')
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _read_depth_mm(path: Path, invalid_mm: tuple[int, ...] = (0,)) -> np.ndarray:
    """uint16 millimetre PNG -> float32 metres with 0 where invalid."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
        raise InputError(f'cannot read depth {path}: expected a single-channel uint16 PNG in millimetres')
    depth_hw = raw.astype(np.float32) * 1e-3
    depth_hw[np.isin(raw, invalid_mm)] = 0.0
    return depth_hw


def _read_matrix(path: Path, shape: tuple[int, int]) -> np.ndarray:
    if not path.is_file():
        raise InputError(f'missing {path}: the capture folder is incomplete')
    values = np.loadtxt(path, dtype=np.float64)
    if values.size != shape[0] * shape[1]:
        raise InputError(f'{path} holds {values.size} numbers, expected a {shape[0]}x{shape[1]} matrix')
    return values.reshape(shape)


def _check_rigid(world_T_cam_44: np.ndarray, source: str) -> None:
    R = world_T_cam_44[:3, :3]
    if not np.all(np.isfinite(world_T_cam_44)) or abs(np.linalg.det(R) - 1.0) > 1e-2:
        raise InputError(f'pose from {source} is not a rigid transform (det R = {np.linalg.det(R):.3f}): '
                         'check that the file holds camera-to-world 4x4 matrices')


def _rotated_world(zup_R_world_33: np.ndarray, world_T_cam_44: np.ndarray) -> np.ndarray:
    zup_T_world_44 = np.eye(4)
    zup_T_world_44[:3, :3] = zup_R_world_33
    return zup_T_world_44 @ world_T_cam_44


def _iter_hololens(root: Path, stride: int) -> Iterator[PosedFrame]:
    colour_paths = _sorted_by_number(list((root / 'color').glob('*.jpg')))
    if not colour_paths:
        raise InputError(f'no color/*.jpg in {root}: is this a HoloLens (DeepVideoMVS) capture?')
    K_33 = _read_matrix(root / 'K.txt', (3, 3))
    poses_path = root / 'poses.txt'
    if not poses_path.is_file():
        raise InputError(f'missing {poses_path}: the capture folder is incomplete')
    poses_n16 = np.loadtxt(poses_path, dtype=np.float64, ndmin=2)
    if poses_n16.shape != (len(colour_paths), 16):
        raise InputError(f'{poses_path} has shape {poses_n16.shape}, expected ({len(colour_paths)}, 16): '
                         'one flattened 4x4 pose per colour frame')
    for index in range(0, len(colour_paths), stride):
        colour_path = colour_paths[index]
        rgb_hw3 = _read_rgb(colour_path)
        depth_hw = _read_depth_mm(root / 'depth' / f'{colour_path.stem}.png')
        world_T_cam_44 = poses_n16[index].reshape(4, 4)
        _check_rigid(world_T_cam_44, f'{poses_path} row {index}')
        height, width = rgb_hw3.shape[:2]
        yield PosedFrame(stamp_ns=_stamp_ns(_frame_number(colour_path)), rgb_hw3=rgb_hw3,
                         intrinsics=Intrinsics.from_K(K_33, width, height),
                         world_T_cam=_rotated_world(ZUP_R_YUP_33, world_T_cam_44), depth_hw=depth_hw)


def zup_R_world_from_gravity(gravity_world_3: np.ndarray) -> np.ndarray:
    """Smallest rotation (3x3) taking the gravity direction of a world frame onto -z.

    Args:
        gravity_world_3: gravity direction in the world frame, any non-zero length.

    Returns:
        zup_R_world_33 such that zup_R_world_33 @ g / |g| = (0, 0, -1).
    """
    g = np.asarray(gravity_world_3, dtype=np.float64).reshape(3)
    norm = np.linalg.norm(g)
    if not np.isfinite(norm) or norm < 1e-9:
        raise InputError(f'gravity direction {g} is zero or not finite: check gravity-direction.txt')
    g = g / norm
    target = np.array([0.0, 0.0, -1.0])
    axis = np.cross(g, target)
    sin_angle, cos_angle = np.linalg.norm(axis), float(np.dot(g, target))
    if sin_angle < 1e-12:
        return np.eye(3) if cos_angle > 0 else np.diag([1.0, -1.0, -1.0])
    rotvec = axis / sin_angle * np.arctan2(sin_angle, cos_angle)
    return cv2.Rodrigues(rotvec)[0]


def depth_in_other_camera(depth_hw: np.ndarray, K_depth_33: np.ndarray, other_T_depth_44: np.ndarray,
                          K_other_33: np.ndarray, width: int, height: int) -> np.ndarray:
    """Re-project a depth image into another pinhole camera (the nearest surface wins per pixel).

    Args:
        depth_hw: float32 (H, W) depth of the depth camera, metres, 0 = invalid.
        K_depth_33: intrinsics of depth_hw.
        other_T_depth_44: rigid transform taking depth-camera points to the other camera (optical frames).
        K_other_33: intrinsics of the other camera; width, height: its image size, pixels.

    Returns:
        float32 (height, width) depth along the other camera's z, metres, 0 where no point lands.
    """
    import open3d as o3d

    depth_max_m = float(np.max(depth_hw, initial=0.0))
    if depth_max_m <= 0.0:
        return np.zeros((height, width), np.float32)
    cloud = o3d.t.geometry.PointCloud.create_from_depth_image(
        o3d.t.geometry.Image(np.ascontiguousarray(depth_hw, dtype=np.float32)), o3d.core.Tensor(K_depth_33),
        depth_scale=1.0, depth_max=depth_max_m + 1.0)
    image = cloud.project_to_depth_image(width, height, o3d.core.Tensor(K_other_33),
                                         o3d.core.Tensor(other_T_depth_44), depth_scale=1.0,
                                         depth_max=depth_max_m + 1.0)
    return np.asarray(image.to_legacy(), dtype=np.float32).reshape(height, width)


def _iter_7scenes(root: Path, stride: int) -> Iterator[PosedFrame]:
    colour_paths = _sorted_by_number(list(root.glob('frame-*.color.jpg')) + list(root.glob('frame-*.color.png')))
    if not colour_paths:
        raise InputError(f'no frame-*.color.jpg in {root}: is this a 7-Scenes sequence folder?')
    K_33 = _read_matrix(root / 'camera-intrinsics.txt', (3, 3))
    zup_R_world_33 = zup_R_world_from_gravity(_read_matrix(root / 'gravity-direction.txt', (3, 1)))
    depth_T_colour_44 = np.linalg.inv(SEVEN_SCENES_COLOUR_T_DEPTH_44)
    for colour_path in colour_paths[::stride]:
        prefix = colour_path.name.split('.')[0]
        rgb_hw3 = _read_rgb(colour_path)
        height, width = rgb_hw3.shape[:2]
        colour = Intrinsics.from_K(SEVEN_SCENES_COLOUR_K_33, 640, 480).scaled(width, height)
        depth_hw = depth_in_other_camera(_read_depth_mm(root / f'{prefix}.depth.png', invalid_mm=(0, 65535)),
                                         K_33, SEVEN_SCENES_COLOUR_T_DEPTH_44, colour.K_33, width, height)
        pose_path = root / f'{prefix}.pose.txt'
        world_T_depth_44 = _read_matrix(pose_path, (4, 4))
        _check_rigid(world_T_depth_44, str(pose_path))
        yield PosedFrame(stamp_ns=_stamp_ns(_frame_number(colour_path)), rgb_hw3=rgb_hw3, intrinsics=colour,
                         world_T_cam=_rotated_world(zup_R_world_33, world_T_depth_44 @ depth_T_colour_44),
                         depth_hw=depth_hw)


def _iter_scannet(root: Path, stride: int) -> Iterator[PosedFrame]:
    colour_paths = _sorted_by_number(list((root / 'color').glob('*.jpg')))
    if not colour_paths:
        raise InputError(f'no color/*.jpg in {root}: is this a ScanNet export (color/, depth/, pose/, intrinsic/)?')
    K_depth_33 = _read_matrix(root / 'intrinsic' / 'intrinsic_depth.txt', (4, 4))[:3, :3]
    for colour_path in colour_paths[::stride]:
        pose_path = root / 'pose' / f'{colour_path.stem}.txt'
        world_T_cam_44 = _read_matrix(pose_path, (4, 4))
        if not np.all(np.isfinite(world_T_cam_44)):
            continue  # ScanNet marks frames whose tracking failed with -inf poses.
        _check_rigid(world_T_cam_44, str(pose_path))
        depth_hw = _read_depth_mm(root / 'depth' / f'{colour_path.stem}.png')
        height, width = depth_hw.shape
        rgb_hw3 = cv2.resize(_read_rgb(colour_path), (width, height), interpolation=cv2.INTER_AREA)
        yield PosedFrame(stamp_ns=_stamp_ns(_frame_number(colour_path)), rgb_hw3=rgb_hw3,
                         intrinsics=Intrinsics.from_K(K_depth_33, width, height),
                         world_T_cam=world_T_cam_44, depth_hw=depth_hw)
