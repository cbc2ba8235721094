"""Posed frames -> contract bag -> posed frames, and `perimeter import` on a tiny ScanNet folder."""
import cv2
import numpy as np
import pytest

from perimeter_nodes.cli import main as cli
from perimeter_nodes.core.io.contract import GROUNDTRUTH_LABELS_TOPIC, read_frames, write_frames
from perimeter_nodes.core.types import Intrinsics, PosedFrame

INTR = Intrinsics(50.0, 50.0, 15.5, 11.5, 32, 24)


def frames(n=4):
    rng = np.random.default_rng(0)
    for i in range(n):
        T = np.eye(4)
        T[:3, 3] = [0.1 * i, 0.0, 1.5]
        rgb = np.clip(np.add.outer(np.arange(24) * 4, np.arange(32) * 3)[..., None] + [0, 40 * i, 90], 0, 255)
        yield PosedFrame(1_000_000_000 + i * 50_000_000, rgb.astype(np.uint8), INTR, T,
                         rng.uniform(0.5, 4.0, (24, 32)).astype(np.float32), np.full((24, 32), i % 4, np.uint8))


@pytest.mark.parametrize('storage,compressed,depth', [('mcap', False, '32FC1'), ('sqlite3', True, '16UC1'),
                                                      ('mcap', False, None)])
def test_roundtrip(tmp_path, storage, compressed, depth):
    path = tmp_path / ('bag.mcap' if storage == 'mcap' and depth else 'bag')
    assert write_frames(frames(), path, storage=storage, compressed=compressed, depth_encoding=depth) == 4
    back = list(read_frames(path, labels_topic=GROUNDTRUTH_LABELS_TOPIC))
    assert len(back) == 4
    for a, b in zip(frames(), back):
        assert a.stamp_ns == b.stamp_ns and b.intrinsics == INTR
        np.testing.assert_allclose(a.world_T_cam, b.world_T_cam, atol=1e-9)
        np.testing.assert_array_equal(a.labels_hw, b.labels_hw)
        if compressed:
            assert np.abs(a.rgb_hw3.astype(int) - b.rgb_hw3).mean() < 6
        else:
            np.testing.assert_array_equal(a.rgb_hw3, b.rgb_hw3)
        if depth is None:
            assert b.depth_hw is None
        else:
            np.testing.assert_allclose(a.depth_hw, b.depth_hw, atol=6e-4 if depth == '16UC1' else 0)


def test_import_scannet_folder(tmp_path):
    root = tmp_path / 'scene0000_00'
    for sub in ('color', 'depth', 'pose', 'intrinsic'):
        (root / sub).mkdir(parents=True)
    K = np.array([[60.0, 0, 31.5, 0], [0, 60.0, 23.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    np.savetxt(root / 'intrinsic' / 'intrinsic_color.txt', K)
    np.savetxt(root / 'intrinsic' / 'intrinsic_depth.txt', K)
    for i in range(3):
        cv2.imwrite(str(root / 'color' / f'{i}.jpg'), np.full((48, 64, 3), 40 * i, np.uint8))
        cv2.imwrite(str(root / 'depth' / f'{i}.png'), np.full((48, 64), 2000, np.uint16))
        T = np.eye(4)
        T[0, 3] = 0.1 * i
        np.savetxt(root / 'pose' / f'{i}.txt', T)
    out = tmp_path / 'scan.mcap'
    assert cli(['import', 'scannet', str(root), '--out', str(out)]) == 0
    back = list(read_frames(out))
    assert len(back) == 3 and back[0].depth_hw.shape == (48, 64)
    assert np.allclose(back[2].depth_hw[back[2].depth_hw > 0], 2.0)
    assert cli(['import', 'scannet', str(tmp_path / 'missing'), '--out', str(tmp_path / 'x.mcap')]) == 2
