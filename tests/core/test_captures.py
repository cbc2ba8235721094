"""Capture readers: tiny folders written by the tests for every format, plus the real captures in
../shared/data (or $PERIMETER_SHARED_DATA) when present."""
from __future__ import annotations

import itertools
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.io.captures import SEVEN_SCENES_COLOUR_K_33, SEVEN_SCENES_COLOUR_T_DEPTH_44, \
    depth_in_other_camera, iter_capture, zup_R_world_from_gravity

SHARED_DATA = Path(os.environ.get('PERIMETER_SHARED_DATA',
                                  Path(__file__).resolve().parents[2].parent / 'shared' / 'data'))


def _write_rgb(path: Path, width: int, height: int, value: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((height, width, 3), value, np.uint8))


def _write_depth_mm(path: Path, depth_mm_hw: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), depth_mm_hw.astype(np.uint16))


def test_scannet_reader_resizes_colour_to_depth_and_skips_invalid_poses(tmp_path: Path):
    K_depth_44 = np.diag([100.0, 100.0, 1.0, 1.0])
    K_depth_44[0, 2], K_depth_44[1, 2] = 31.5, 23.5
    (tmp_path / 'intrinsic').mkdir()
    np.savetxt(tmp_path / 'intrinsic' / 'intrinsic_depth.txt', K_depth_44)
    np.savetxt(tmp_path / 'intrinsic' / 'intrinsic_color.txt', K_depth_44 * np.diag([2.0, 2.0, 1.0, 1.0]))
    depth_mm_hw = np.full((48, 64), 1500)
    depth_mm_hw[0, 0] = 0
    for index in (0, 1, 2, 10):
        _write_rgb(tmp_path / 'color' / f'{index}.jpg', 128, 96, 10 * index)
        _write_depth_mm(tmp_path / 'depth' / f'{index}.png', depth_mm_hw)
        pose_44 = np.eye(4)
        pose_44[0, 3] = index
        (tmp_path / 'pose').mkdir(exist_ok=True)
        np.savetxt(tmp_path / 'pose' / f'{index}.txt', np.full((4, 4), -np.inf) if index == 1 else pose_44)
    frames = list(iter_capture('scannet', tmp_path))
    assert [f.world_T_cam[0, 3] for f in frames] == [0.0, 2.0, 10.0]  # frame 1 has an invalid pose
    assert [f.stamp_ns for f in frames] == [0, 66_666_667, 333_333_333]
    first = frames[0]
    assert first.rgb_hw3.shape == (48, 64, 3) and first.rgb_hw3.dtype == np.uint8
    assert first.depth_hw.dtype == np.float32 and first.depth_hw[1, 1] == pytest.approx(1.5)
    assert first.depth_hw[0, 0] == 0.0
    assert (first.intrinsics.fx, first.intrinsics.width, first.intrinsics.height) == (100.0, 64, 48)
    assert [f.world_T_cam[0, 3] for f in iter_capture('scannet', tmp_path, stride=2)] == [0.0, 2.0]


def test_hololens_reader_rotates_y_up_world_to_z_up(tmp_path: Path):
    np.savetxt(tmp_path / 'K.txt', np.array([[50.0, 0, 15.5], [0, 50.0, 11.5], [0, 0, 1]]))
    cam_looking_along_minus_z_44 = np.diag([1.0, -1.0, -1.0, 1.0])  # camera y (down) = world -y (gravity)
    cam_looking_along_minus_z_44[:3, 3] = [1.0, 2.0, 3.0]
    np.savetxt(tmp_path / 'poses.txt', np.stack([cam_looking_along_minus_z_44.ravel()] * 2))
    for number in (3, 4):
        _write_rgb(tmp_path / 'color' / f'{number:05d}.jpg', 32, 24, 50)
        _write_depth_mm(tmp_path / 'depth' / f'{number:05d}.png', np.full((24, 32), 2000))
    frames = list(iter_capture('hololens', tmp_path))
    assert len(frames) == 2 and frames[0].stamp_ns == 100_000_000
    world_T_cam = frames[0].world_T_cam
    assert np.allclose(world_T_cam[:3, 3], [1.0, -3.0, 2.0])  # (x, y, z) -> (x, -z, y)
    assert np.allclose(world_T_cam[:3, 1], [0.0, 0.0, -1.0])  # camera down is world -z
    assert frames[0].depth_hw[0, 0] == pytest.approx(2.0)


def test_7scenes_reader_uses_gravity_and_puts_depth_in_the_colour_camera(tmp_path: Path):
    np.savetxt(tmp_path / 'camera-intrinsics.txt', np.array([[585.0, 0, 320], [0, 585.0, 240], [0, 0, 1]]))
    np.savetxt(tmp_path / 'gravity-direction.txt', np.array([0.0, 1.0, 0.0]))  # y-down world
    depth_mm_hw = np.full((480, 640), 1200)
    depth_mm_hw[220:260, 280:320] = 0
    depth_mm_hw[220:260, 320:360] = 65535
    for number in (0, 3):
        _write_rgb(tmp_path / f'frame-{number:06d}.color.jpg', 640, 480, 80)
        _write_depth_mm(tmp_path / f'frame-{number:06d}.depth.png', depth_mm_hw)
        np.savetxt(tmp_path / f'frame-{number:06d}.pose.txt', np.eye(4))
    frames = list(iter_capture('7scenes', tmp_path))
    assert [f.stamp_ns for f in frames] == [0, 100_000_000]
    frame = frames[0]
    assert frame.rgb_hw3.shape == (480, 640, 3) and frame.depth_hw.shape == (480, 640)
    assert np.allclose(frame.intrinsics.K_33, SEVEN_SCENES_COLOUR_K_33)
    assert np.allclose(frame.world_T_cam[:3, 1], [0.0, 0.0, -1.0], atol=0.02)  # camera y (down, = gravity) -> -z
    # The colour camera is the depth camera's pose composed with the calibration: 2.6 cm along its x.
    depth_T_colour_44 = np.linalg.inv(SEVEN_SCENES_COLOUR_T_DEPTH_44)
    assert np.allclose(frame.world_T_cam[:3, 3], zup_R_world_from_gravity(np.array([0.0, 1.0, 0.0]))
                       @ depth_T_colour_44[:3, 3])
    assert abs(np.linalg.norm(frame.world_T_cam[:3, 3]) - 0.0256) < 1e-3
    # Depth of the fronto-parallel plane at 1.2 m, re-projected: about 1.2 m where the depth camera saw it,
    # empty where it saw nothing (0 and 65535), and empty beyond its narrower field of view.
    valid_m = frame.depth_hw[frame.depth_hw > 0]
    assert np.allclose(valid_m, 1.2, atol=0.015)  # the colour camera is tilted 0.65 deg
    assert 0.6 < valid_m.size / frame.depth_hw.size < 0.85
    assert np.all(frame.depth_hw[232:248, 300:340] == 0.0)
    assert frame.depth_hw[240, 200] > 0 and frame.depth_hw[5, 5] == 0.0


def test_depth_in_other_camera_keeps_the_nearest_surface():
    K_33 = np.array([[100.0, 0.0, 31.5], [0.0, 100.0, 23.5], [0.0, 0.0, 1.0]])
    depth_hw = np.full((48, 64), 2.0, np.float32)
    depth_hw[:, :8] = 0.0
    same = depth_in_other_camera(depth_hw, K_33, np.eye(4), K_33, 64, 48)
    assert np.allclose(same, depth_hw)
    # A camera 0.1 m to the left (other_T_depth moves points +0.1 m along x) sees the 2 m plane shifted
    # right by 100 * 0.1 / 2 = 5 pixels and a 1 m box by 10: where both land, the nearer box wins.
    depth_hw[20:28, 30:34] = 1.0
    other_T_depth_44 = np.eye(4)
    other_T_depth_44[0, 3] = 0.1
    moved = depth_in_other_camera(depth_hw, K_33, other_T_depth_44, K_33, 64, 48)
    assert moved[10, 8 + 5 + 1] == pytest.approx(2.0) and moved[10, 8 + 5 - 2] == 0.0
    assert np.all(moved[21:27, 41:43] == pytest.approx(1.0))
    assert not np.any(depth_in_other_camera(np.zeros((48, 64), np.float32), K_33, np.eye(4), K_33, 64, 48))


def test_gravity_rotation_and_reader_errors(tmp_path: Path):
    for gravity_3 in ([0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.3, -0.9, 0.2]):
        zup_R_world_33 = zup_R_world_from_gravity(np.array(gravity_3))
        g = np.array(gravity_3) / np.linalg.norm(gravity_3)
        assert np.allclose(zup_R_world_33 @ g, [0.0, 0.0, -1.0]) and np.isclose(np.linalg.det(zup_R_world_33), 1.0)
    with pytest.raises(InputError, match='unknown capture format'):
        iter_capture('kitti', tmp_path)
    with pytest.raises(InputError, match='does not exist'):
        iter_capture('scannet', tmp_path / 'absent')
    with pytest.raises(InputError, match='no color'):
        next(iter_capture('scannet', tmp_path))


@pytest.mark.parametrize('name, fmt, size', [('hololens_office', 'hololens', (360, 540)),
                                             ('7scenes_redkitchen', '7scenes', (480, 640))])
def test_real_captures_read_with_gravity_along_minus_z(name: str, fmt: str, size: tuple[int, int]):
    folder = SHARED_DATA / name
    if not folder.is_dir():
        pytest.skip(f'real capture {folder} is absent: put the shared data at ../shared/data or set '
                    'PERIMETER_SHARED_DATA')
    frames = list(itertools.islice(iter_capture(fmt, folder, stride=40), 5))
    assert len(frames) == 5
    for frame in frames:
        assert frame.rgb_hw3.shape == (*size, 3) and frame.depth_hw.shape == size
        valid_m = frame.depth_hw[frame.depth_hw > 0]
        assert valid_m.size > 0.3 * frame.depth_hw.size and 0.3 < np.median(valid_m) < 6.0
    # The cameras are held roughly upright: their y axis (image down) points down the world z axis.
    mean_down_3 = np.mean([frame.world_T_cam[:3, 1] for frame in frames], axis=0)
    assert mean_down_3[2] < -0.7
