"""End to end through the real DDS graph: synthetic bag -> replay -> perimeter.json vs ground truth."""
import json

import numpy as np
import pytest

from perimeter_nodes.cli import main as cli
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.io.bag import BagReader
from perimeter_nodes.core.io.report import read_polygon_json

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def rect_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'rect.mcap'
    assert cli(['synth', str(path), '--kind', 'rectangle', '--seed', '11', '--frames', '150',
                '--width', '160', '--height', '120']) == 0
    return path


def test_replay_multi_process_recovers_the_room(rect_bag, tmp_path, capsys):
    out = tmp_path / 'out'
    assert cli(['replay', str(rect_bag), '--out', str(out), '--no-progress']) == 0
    result = json.loads((out / 'perimeter.json').read_text())
    assert set(result) >= {'frame_id', 'stamp_ns', 'polygon', 'area_m2', 'perimeter_m', 'frames_in',
                           'keyframes_used', 'timings_ms'}
    assert result['frame_id'] == 'map' and result['frames_in'] == 150 and result['keyframes_used'] > 100
    metrics = evaluate_polygon(np.asarray(result['polygon']), read_polygon_json(rect_bag.with_name('rect.gt.json')))
    assert metrics.iou > 0.85, metrics
    assert {'depth', 'segmentation', 'fusion', 'culling', 'clustering', 'polygon'} <= set(result['timings_ms'])
    assert (out / 'perimeter.png').stat().st_size > 10_000
    recorded = BagReader(out / 'output.mcap').topics
    assert {'/perimeter/depth', '/perimeter/labels', '/perimeter/wall_points', '/perimeter/polygon',
            '/perimeter/markers', '/perimeter/rooms'} <= set(recorded)
    # One room, and the same one in perimeter.json.
    assert len(result['rooms']) == 1
    room = evaluate_polygon(np.asarray(result['rooms'][0]['polygon']),
                            read_polygon_json(rect_bag.with_name('rect.gt.json')))
    assert room.iou > 0.85, room
    assert recorded['/perimeter/depth'][1] == 150
    assert 'polygon (' in capsys.readouterr().out
    mcap_bytes = (out / 'output.mcap').read_bytes()
    assert cli(['replay', str(rect_bag), '--out', str(out), '--no-progress']) == 2   # an earlier run is kept
    err = capsys.readouterr().err
    assert 'already holds a replay' in err and '--force' in err
    assert (out / 'output.mcap').read_bytes() == mcap_bytes


def test_replay_single_process_sqlite_compressed_16bit(tmp_path):
    bag = tmp_path / 'lroom'
    assert cli(['synth', str(bag), '--kind', 'L', '--seed', '12', '--frames', '150', '--width', '160',
                '--height', '120', '--storage', 'sqlite3', '--compressed', '--depth', '16UC1']) == 0
    out = tmp_path / 'out'
    assert cli(['replay', str(bag), '--out', str(out), '--single-process', '--no-progress']) == 0
    result = json.loads((out / 'perimeter.json').read_text())
    metrics = evaluate_polygon(np.asarray(result['polygon']), read_polygon_json(tmp_path / 'lroom.gt.json'))
    assert metrics.iou > 0.8, metrics


def test_replay_reports_missing_topics(tmp_path, rect_bag, capsys):
    from perimeter_nodes.core.io.bag import BagWriter
    only_images = tmp_path / 'images_only.mcap'
    with BagWriter(only_images) as w:
        for msg in BagReader(rect_bag).messages(['/camera/image_raw']):
            w.write(msg.topic, msg.msgtype, msg.log_time_ns, msg.raw)
    assert cli(['replay', str(only_images), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert 'no camera_info for /camera/image_raw' in err and '/camera/image_raw (sensor_msgs/msg/Image' in err
    assert cli(['replay', str(tmp_path / 'absent.mcap'), '--out', str(tmp_path / 'o')]) == 2
    assert 'does not exist' in capsys.readouterr().err


def test_replay_rejects_empty_bags_and_wrong_types(tmp_path, capsys):
    from perimeter_nodes.core.io import messages as m
    from perimeter_nodes.core.io.bag import BagWriter
    empty = tmp_path / 'empty.mcap'
    BagWriter(empty).close()
    assert cli(['replay', str(empty), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert 'no colour camera' in err and 'It has: no topics' in err
    wrong = tmp_path / 'wrong.mcap'
    with BagWriter(wrong) as w:  # a PoseStamped where the image should be
        w.write_msg('/camera/image_raw', 0, m.matrix_to_pose(np.eye(4), 0))
    assert cli(['replay', str(wrong), '--out', str(tmp_path / 'o')]) == 2
    assert 'unexpected types' in capsys.readouterr().err


def test_fast_head_turns_and_dropped_frames_keep_the_map(tmp_path):
    """A headset at 1.5-2 m/s whose head snaps round at several hundred deg/s, a tenth of the frames
    lost: every pose jump it shows is motion, so the map is never moved (it once was, to IoU 0.3)."""
    bag = tmp_path / 'fast.mcap'
    assert cli(['synth', str(bag), '--kind', 'U', '--seed', '17', '--frames', '200', '--width', '160',
                '--height', '120', '--path', 'fast', '--drop-frames', '0.1']) == 0
    out = tmp_path / 'out'
    assert cli(['replay', str(bag), '--out', str(out), '--no-progress']) == 0
    result = json.loads((out / 'perimeter.json').read_text())
    metrics = evaluate_polygon(np.asarray(result['polygon']), read_polygon_json(tmp_path / 'fast.gt.json'))
    assert metrics.iou >= 0.95, metrics
    fuser_log = (out / 'logs' / 'tsdf_fuser.log').read_text()
    assert 'map frame correction verified' not in fuser_log


def test_an_rgb_only_camera_turning_on_the_spot_gives_the_room(tmp_path):
    """A plain camera that only turns and nods at one spot (no translation, so no stereo): the
    walls come from where they stand on the floor (given at z = 0), and every frame is fused."""
    bag = tmp_path / 'spin.mcap'
    assert cli(['synth', str(bag), '--kind', 'L', '--seed', '31', '--frames', '150', '--path', 'spin',
                '--depth', 'none']) == 0
    out = tmp_path / 'out'
    assert cli(['replay', str(bag), '--out', str(out), '--floor-z', '0', '--no-progress']) == 0
    result = json.loads((out / 'perimeter.json').read_text())
    assert result['frames_in'] == 150 and result['keyframes_used'] == 150
    metrics = evaluate_polygon(np.asarray(result['polygon']), read_polygon_json(tmp_path / 'spin.gt.json'))
    assert metrics.iou >= 0.85, metrics
    params = (out / 'params.yaml').read_text()
    assert 'floor_z_m: 0.0' in params


def test_an_rgb_only_walk_with_the_floor_given_skips_stereo_once_the_floor_scan_has_walls(tmp_path):
    """With the floor given, stereo depth is of use only until the floor scan finds walls
    (tsdf_fuser says so on /perimeter/stereo_wanted); mvs_depth then gives keyframes none, and
    the walls still come from the floor scan."""
    bag = tmp_path / 'walk.mcap'
    assert cli(['synth', str(bag), '--kind', 'rectangle', '--seed', '36', '--frames', '120', '--path', 'walk',
                '--depth', 'none']) == 0
    out = tmp_path / 'out'
    assert cli(['replay', str(bag), '--out', str(out), '--floor-z', '0', '--no-progress']) == 0
    assert 'the fusion has no use for stereo depth now' in (out / 'logs' / 'mvs_depth.log').read_text()
    result = json.loads((out / 'perimeter.json').read_text())
    metrics = evaluate_polygon(np.asarray(result['polygon']), read_polygon_json(tmp_path / 'walk.gt.json'))
    # the room, not a stray polygon: its door opens onto a hall whose far wall the short walk reads
    # through it (the accuracy on such rooms is the benchmarks' business)
    assert metrics.iou >= 0.5, metrics


@pytest.mark.slow
def test_the_kitchen_corner_is_an_open_result_without_invented_corners(tmp_path):
    """The real 7-Scenes kitchen (two walls of a corner seen), replayed with its sensor depth: the
    result says it is open, and no corner lies more than 0.5 m from the wall points or the camera
    path (it once closed into a 21 m2 triangle with corners metres from any wall)."""
    import os
    from pathlib import Path

    from scipy.spatial import cKDTree

    from perimeter_nodes.core.io import messages as m
    shared = Path(os.environ.get('PERIMETER_SHARED_DATA', Path(__file__).resolve().parents[3] / 'shared' / 'data'))
    folder = shared / '7scenes_redkitchen'
    if not folder.is_dir():
        pytest.skip(f'real capture {folder} is absent: put the shared data at ../shared/data or set '
                    'PERIMETER_SHARED_DATA')
    bag = tmp_path / 'kitchen.mcap'
    assert cli(['import', '7scenes', str(folder), '--out', str(bag)]) == 0
    assert cli(['replay', str(bag), '--out', str(tmp_path / 'out'), '--no-progress']) == 0
    result = json.loads((tmp_path / 'out' / 'perimeter.json').read_text())
    assert result['closed'] is False and any(w['open'] for w in result['walls'])
    clouds = {}
    for msg in BagReader(tmp_path / 'out' / 'output.mcap').messages(['/perimeter/wall_points', '/perimeter/viewpoints']):
        clouds[msg.topic] = m.cloud_to_points(m.deserialize(msg.raw, m.POINT_CLOUD2))[:, :2]
    observed = cKDTree(np.vstack([clouds['/perimeter/wall_points'], clouds['/perimeter/viewpoints']]))
    assert observed.query(np.asarray(result['polygon']))[0].max() <= 0.5


def _with_bombs(bag, out, every=40):
    """A copy of a compressed-colour bag in which every `every`-th colour image is a 0.4 MB PNG that
    decodes to 12000 x 12000 (a decompression bomb); returns how many were planted."""
    import cv2

    from perimeter_nodes.core.io import messages as m
    from perimeter_nodes.core.io.bag import BagWriter
    ok, bomb = cv2.imencode('.png', np.zeros((12000, 12000), np.uint8))
    planted, n = 0, 0
    with BagWriter(out) as w:
        for msg in BagReader(bag).messages():
            raw = msg.raw
            if msg.topic == '/camera/image_raw/compressed':
                n += 1
                if n % every == 0:
                    image = m.deserialize(raw, m.COMPRESSED_IMAGE)
                    image.data, image.format = bomb.reshape(-1), 'png'
                    raw, planted = m.serialize(image), planted + 1
            w.write(msg.topic, msg.msgtype, msg.log_time_ns, raw)
    return planted


def test_decompression_bombs_among_good_frames_are_refused_and_the_room_recovered(tmp_path):
    bag = tmp_path / 'jpeg.mcap'
    assert cli(['synth', str(bag), '--kind', 'rectangle', '--seed', '18', '--frames', '150', '--width', '160',
                '--height', '120', '--compressed']) == 0
    bombed = tmp_path / 'bombed.mcap'
    assert _with_bombs(bag, bombed) == 3
    (tmp_path / 'bombed.gt.json').write_text((tmp_path / 'jpeg.gt.json').read_text())
    out = tmp_path / 'out'
    assert cli(['replay', str(bombed), '--out', str(out), '--no-progress']) == 0
    result = json.loads((out / 'perimeter.json').read_text())
    assert evaluate_polygon(np.asarray(result['polygon']), read_polygon_json(tmp_path / 'bombed.gt.json')).iou >= 0.95
    assert 'refused before decoding' in (out / 'logs' / 'mvs_depth.log').read_text()
    for log in (out / 'logs').glob('*.log'):
        assert 'Traceback' not in log.read_text(), log


@pytest.mark.parametrize('layout, depth, pose_source, single', [
    ('realsense', 'compressedDepth', 'tf', False), ('zed', 'native', 'odometry', True)])
def test_a_robot_bag_replays_with_no_options(tmp_path, layout, depth, pose_source, single):
    """A bag as a RealSense robot records it (driver names, aligned 16-bit depth as compressedDepth,
    the pose only on TF through map -> odom -> base_link -> camera_link -> optical frame at 50 Hz) or
    as a ZED with Odometry: `perimeter replay BAG --out DIR` alone finds the camera and its pose,
    reaches the contract bags' accuracy and records a keepout mask; every recorded topic reads with
    the MCAP project's own ROS 2 reader."""
    from collections import Counter

    from mcap_ros2.reader import read_ros2_messages
    from shapely.geometry import Polygon
    bag = tmp_path / f'{layout}.mcap'
    assert cli(['synth', str(bag), '--kind', 'L', '--seed', '12', '--frames', '150', '--width', '160',
                '--height', '120', '--layout', layout, '--depth', depth, '--pose-source', pose_source]) == 0
    out = tmp_path / 'out'
    assert cli(['replay', str(bag), '--out', str(out), '--no-progress'] + (['--single-process'] if single else [])) == 0
    result = json.loads((out / 'perimeter.json').read_text())
    metrics = evaluate_polygon(np.asarray(result['polygon']), read_polygon_json(tmp_path / f'{layout}.gt.json'))
    assert metrics.iou > 0.95 and result['keyframes_used'] >= 140, metrics
    read = Counter(m.channel.topic for m in read_ros2_messages(str(out / 'output.mcap')))
    assert read == Counter({t: n for t, (_, n) in BagReader(out / 'output.mcap').topics.items()})
    assert read['/perimeter/keepout_mask'] >= 1 and read['/perimeter/depth'] == 150
    *_, mask = (m.ros_msg for m in read_ros2_messages(str(out / 'output.mcap'), topics=['/perimeter/keepout_mask']))
    cells = np.asarray(mask.data, np.int8)
    inside_m2 = (cells == 0).sum() * mask.info.resolution ** 2       # the interior, less half the walls' thickness
    gt_m2 = Polygon(read_polygon_json(tmp_path / f'{layout}.gt.json')).area
    assert {int(v) for v in np.unique(cells)} == {0, 100} and 0.85 < inside_m2 / gt_m2 < 1.02, (inside_m2, gt_m2)


def test_the_demo_bag_reads_with_mcap_ros2_support():
    from pathlib import Path

    from mcap_ros2.reader import read_ros2_messages
    demo = Path(__file__).resolve().parents[2] / 'bags' / 'demo_room.mcap'
    seen = {m.channel.topic for m in read_ros2_messages(str(demo))}
    assert seen == {'/camera/pose', '/camera/camera_info', '/camera/image_raw/compressed', '/camera/depth/image_raw',
                    '/groundtruth/labels'}
