"""`perimeter depth-eval` on a tiny synthetic RGB-D bag that the test writes itself: a 128x96 camera
sliding sideways 6 cm per frame in a rendered room, so every reference after the first has neighbours."""
from __future__ import annotations

import json

import numpy as np
import pytest

from perimeter_nodes.cli import main
from perimeter_nodes.core.io.contract import write_frames
from perimeter_nodes.core.synthetic.sequence import generate_sequence
from perimeter_nodes.core.synthetic.render import render
from perimeter_nodes.core.types import PosedFrame

N_FRAMES = 6
STEP_M = 0.06


def _sliding_frames() -> list[PosedFrame]:
    seq = generate_sequence(seed=11, kind='rectangle', n_frames=2, width=128, height=96, rate_hz=15.0)
    start_world_T_cam = seq.poses_n44[0]
    frames = []
    for index in range(N_FRAMES):
        world_T_cam = start_world_T_cam.copy()
        world_T_cam[:3, 3] += index * STEP_M * start_world_T_cam[:3, 0]  # along the camera's x axis
        view = render(seq.scene, seq.intrinsics, world_T_cam, np.random.default_rng(index), noise=False)
        frames.append(PosedFrame(int(seq.stamps_ns[0]) + index * 66_666_667, view.rgb_hw3, seq.intrinsics,
                                 world_T_cam, view.depth_hw))
    return frames


@pytest.fixture(scope='module')
def rgbd_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('depth_eval') / 'slide.mcap'
    write_frames(_sliding_frames(), path)
    return path


def test_depth_eval_prints_sane_json(rgbd_bag, capsys):
    assert main(['depth-eval', str(rgbd_bag), '--json', '--stride', '1', '--neighbours', '2',
                 '--working-width', '128']) == 0
    result = json.loads(capsys.readouterr().out)
    assert {'rel', 'rmse_m', 'kept_fraction', 'frames_evaluated'} <= result.keys()
    assert result['frames_read'] == N_FRAMES
    assert result['frames_evaluated'] == N_FRAMES - 1  # frame 0 has no past neighbour
    assert result['consistency'] and 1.0 <= result['mean_neighbours'] <= 2.0
    assert result['frames_without_neighbours'] == 1
    assert 0.05 < result['kept_fraction'] <= 1.0
    assert 0.0 <= result['rel'] < 0.25 and 0.0 <= result['rmse_m'] < 1.5


def test_depth_eval_rejects_a_bag_without_depth(tmp_path, capsys):
    rgb_only = tmp_path / 'rgb_only.mcap'
    write_frames(_sliding_frames()[:2], rgb_only, depth_encoding=None)
    assert main(['depth-eval', str(rgb_only)]) == 2
    assert 'has no /camera/depth/image_raw' in capsys.readouterr().err
