"""Wall depth from floor and ceiling contacts (core/fusion/completion.py) on rendered synthetic views."""
import numpy as np
import pytest

from perimeter_nodes.core.errors import ConfigError, InputError
from perimeter_nodes.core.fusion.completion import CompletionConfig, WallCompleter, contact_rows
from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
from perimeter_nodes.core.types import LABEL_CEILING, LABEL_FLOOR, LABEL_WALL


@pytest.fixture(scope='module')
def room_views():
    """Every 4th of 60 frames of a rectangle room: (true labels, true depth, K, world_T_cam)."""
    sequence = generate(SynthConfig(seed=7, kind='rectangle', n_frames=60, noise=False))
    views = []
    for index in range(0, 60, 4):
        view = sequence.render_frame(index)
        views.append((view.labels_hw, view.depth_hw, sequence.intrinsics.K_33, sequence.poses_n44[index]))
    return sequence, views


def test_contact_rows_find_the_wall_foot_and_top():
    labels_hw = np.full((10, 3), LABEL_WALL, np.uint8)
    labels_hw[:2, :] = LABEL_CEILING
    labels_hw[7:, :2] = LABEL_FLOOR           # column 2 has no floor below its wall
    cols, rows = contact_rows(labels_hw, LABEL_FLOOR, min_run_px=3)
    assert cols.tolist() == [0, 1] and rows.tolist() == [6, 6]
    cols, rows = contact_rows(labels_hw, LABEL_CEILING, min_run_px=2)
    assert cols.tolist() == [0, 1, 2] and rows.tolist() == [2, 2, 2]
    assert contact_rows(labels_hw, LABEL_CEILING, min_run_px=3)[0].size == 0   # only 2 ceiling rows


def test_plain_walls_get_the_depth_of_their_floor_and_ceiling_contacts(room_views):
    sequence, views = room_views
    completer = WallCompleter()
    filled = correct = 0
    for labels_hw, depth_hw, K_33, world_T_cam in views:
        stereo_hw = np.where(labels_hw == LABEL_FLOOR, depth_hw, 0.0).astype(np.float32)  # plain walls: no depth
        completed_hw = completer.complete(stereo_hw, labels_hw, K_33, world_T_cam)
        assert np.array_equal(completed_hw[labels_hw != LABEL_WALL], stereo_hw[labels_hw != LABEL_WALL])
        got = (completed_hw > 0) & (labels_hw == LABEL_WALL)
        filled += int(got.sum())
        correct += int((np.abs(completed_hw[got] / depth_hw[got] - 1.0) < 0.03).sum())
    assert completer.floor_z_m == pytest.approx(0.0, abs=0.01)                  # the floor is z = 0
    assert completer.ceiling_z_m == pytest.approx(sequence.plan.height_m, abs=0.05)
    total_wall = sum(int((v[0] == LABEL_WALL).sum()) for v in views)
    assert filled > 0.1 * total_wall and correct > 0.95 * filled


def test_nothing_is_filled_before_the_floor_is_measured_and_bad_input_is_refused(room_views):
    _, views = room_views
    labels_hw, depth_hw, K_33, world_T_cam = views[0]
    completer = WallCompleter()
    empty_hw = np.zeros_like(depth_hw)
    assert np.array_equal(completer.complete(empty_hw, labels_hw, K_33, world_T_cam), empty_hw)
    assert completer.floor_z_m is None and completer.ceiling_z_m is None
    with pytest.raises(InputError, match='differ in size'):
        completer.complete(empty_hw[:-1], labels_hw, K_33, world_T_cam)
    with pytest.raises(ConfigError):
        CompletionConfig(min_run_px=0)


def test_floor_contacts_need_floor_depth_on_the_floor_plane_below_them(room_views):
    # A furniture top labelled floor (here: the floor depth 20 % short of the floor plane) or a
    # floor without any depth gives no wall depth; the true floor does.
    _, views = room_views
    completer = WallCompleter(CompletionConfig(use_ceiling=False))
    for labels_hw, depth_hw, K_33, world_T_cam in views:
        completer.complete(np.where(labels_hw == LABEL_FLOOR, depth_hw, 0.0), labels_hw, K_33, world_T_cam)
    fills = []
    for labels_hw, depth_hw, K_33, world_T_cam in views:
        floor_hw = np.where(labels_hw == LABEL_FLOOR, depth_hw, 0.0).astype(np.float32)
        fills.append([int((completer.wall_depth(scale * floor_hw, labels_hw, K_33, world_T_cam) > 0).sum())
                      for scale in (1.0, 0.8, 0.0)])
    fills_v3 = np.array(fills)
    assert fills_v3[:, 0].max() > 1000
    assert fills_v3[:, 1].max() == 0 and fills_v3[:, 2].max() == 0
