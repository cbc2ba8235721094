"""Nodes survive bad messages: each is skipped, counted, and the next good frame still goes through."""
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from perimeter_nodes.core.io import messages as m
from perimeter_nodes.core.types import Intrinsics
from perimeter_nodes.ros.qos import sensor_qos, stream_qos

pytestmark = pytest.mark.ros
INTR = Intrinsics(80.0, 80.0, 39.5, 29.5, 80, 60)
R_LOOK_X = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)  # optical z along map +x


class Feeder:
    def __init__(self, tester):
        qos = sensor_qos('reliable', 50)
        self.pubs = {'image': tester.create_publisher(Image, '/camera/image_raw', qos),
                     'compressed': tester.create_publisher(CompressedImage, '/camera/image_raw/compressed', qos),
                     'info': tester.create_publisher(CameraInfo, '/camera/camera_info', qos),
                     'pose': tester.create_publisher(PoseStamped, '/camera/pose', qos),
                     'depth': tester.create_publisher(Image, '/camera/depth/image_raw', qos)}
        self.depth_out = []
        tester.create_subscription(Image, '/perimeter/depth', lambda raw: self.depth_out.append(raw), stream_qos(),
                                   raw=True)

    def send(self, key, msg):
        self.pubs[key].publish(msg if isinstance(msg, bytes) else m.serialize(msg))

    def good_frame(self, stamp_ns, depth_m=3.0):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_LOOK_X, [0, 0, 1.5]
        self.send('info', m.intrinsics_to_camera_info(INTR, stamp_ns, 'cam'))
        self.send('pose', m.matrix_to_pose(T, stamp_ns))
        self.send('image', m.rgb_to_image(np.full((60, 80, 3), 128, np.uint8), stamp_ns, 'cam'))
        self.send('depth', m.depth_to_image(np.full((60, 80), depth_m, np.float32), stamp_ns, 'cam'))


def test_bad_messages_are_counted_and_skipped(ros_graph, wait_for):
    nodes, tester = ros_graph
    feed = Feeder(tester)
    mvs, seg = nodes['MvsDepthNode'], nodes['WallSegNode']
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in feed.pubs.values()))
    feed.good_frame(1_000_000_000)
    assert wait_for(lambda: len(feed.depth_out) == 1)

    t = 2_000_000_000
    bad_image = m.rgb_to_image(np.zeros((60, 80, 3), np.uint8), t, 'cam')
    bad_image.encoding = 'yuv422'
    feed.send('image', bad_image)
    short = m.rgb_to_image(np.zeros((60, 80, 3), np.uint8), t, 'cam')
    short.step = 10
    feed.send('image', short)
    feed.send('image', m.rgb_to_image(np.zeros((30, 40, 3), np.uint8), t, 'cam'))  # not camera_info's size
    corrupt = m.rgb_to_compressed(np.zeros((60, 80, 3), np.uint8), t, 'cam')
    corrupt.data = corrupt.data[:20]
    feed.send('compressed', corrupt)
    feed.send('image', b'\x00\x01\x00\x00garbage')  # undecodable CDR
    pose = m.matrix_to_pose(np.eye(4), t)
    pose.pose.orientation.w = float('nan')
    feed.send('pose', pose)
    feed.send('pose', m.matrix_to_pose(np.eye(4), t, 'odom'))
    info = m.intrinsics_to_camera_info(INTR, t, 'cam')
    info.k[:] = 0
    feed.send('info', info)
    depth = m.depth_to_image(np.zeros((60, 80), np.float32), t, 'cam')
    depth.encoding = '8UC3'
    feed.send('depth', depth)

    expected = {'bad_image': 2, 'image_size_mismatch': 1, 'bad_compressed_image': 1, 'bad_pose': 1,
                'pose_wrong_frame': 1, 'bad_camera_info': 1, 'bad_depth': 1}
    assert wait_for(lambda: all(mvs.counters[k] >= n for k, n in expected.items())), dict(mvs.counters)
    assert wait_for(lambda: seg.counters['bad_pose'] >= 1 and seg.counters['pose_wrong_frame'] >= 1), \
        dict(seg.counters)  # wall_seg gets the same messages on its own subscriptions, maybe later

    # NaN / negative / inf depth and a depth image of another resolution and aspect still give a
    # frame (resized to the colour image, with a warning: unregistered depth)
    t = 3_000_000_000
    feed.good_frame(t, depth_m=np.nan)
    d = np.full((100, 160), 2.0, np.float32)
    d[0, 0] = -1
    d[1, 1] = np.inf
    feed.send('depth', m.depth_to_image(d, t + 100_000_000, 'cam'))
    feed.send('image', m.rgb_to_image(np.full((60, 80, 3), 128, np.uint8), t + 100_000_000, 'cam'))
    assert wait_for(lambda: len(feed.depth_out) >= 3), dict(mvs.counters)
    last = m.image_to_depth(m.deserialize(feed.depth_out[-1], m.IMAGE))
    assert last.shape == (60, 80) and np.all(np.isfinite(last)) and last.max() == pytest.approx(2.0)
    assert mvs.counters['depth_resized'] >= 1


def test_a_depth_topic_that_stops_falls_back_to_stereo_and_back(ros_graph, wait_for):
    """auto depth: once sensor depth has come, a depth topic that goes silent for more than
    depth_timeout_s (2 s of stream time) must not leave the graph blind: mvs_depth falls back to
    multi-view stereo, says so, and passes sensor depth through again when it returns."""
    nodes, tester = ros_graph
    feed = Feeder(tester)
    mvs = nodes['MvsDepthNode']
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in feed.pubs.values()))
    for i in range(3):
        feed.good_frame(1_000_000_000 + i * 100_000_000)
    assert wait_for(lambda: len(feed.depth_out) == 3)
    assert mvs.diagnostic_values['depth_source_in_use'] == 'sensor'
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_LOOK_X, [0, 0, 1.5]
    for i in range(40):                     # 4 s of frames without depth
        stamp = 1_300_000_000 + i * 100_000_000
        feed.send('info', m.intrinsics_to_camera_info(INTR, stamp, 'cam'))
        feed.send('pose', m.matrix_to_pose(T, stamp))
        feed.send('image', m.rgb_to_image(np.full((60, 80, 3), 128, np.uint8), stamp, 'cam'))
    assert wait_for(lambda: mvs.counters['depth_fallback'] == 1), dict(mvs.counters)
    assert wait_for(lambda: mvs.diagnostic_values['depth_source_in_use'] == 'mvs')
    assert wait_for(lambda: mvs.counters['frame_unmatched'] >= 10), dict(mvs.counters)  # waited for depth, then not
    n_out = len(feed.depth_out)
    feed.good_frame(6_000_000_000)
    assert wait_for(lambda: len(feed.depth_out) == n_out + 1)
    assert mvs.diagnostic_values['depth_source_in_use'] == 'sensor'


def test_the_estimator_publishes_polygon_markers_and_grid_all_or_none(ros_graph, monkeypatch, tmp_path):
    """An output that cannot be made (here the grid) publishes none of the three, and the node
    keeps the perimeter it had; a ~/load of such a perimeter is refused and replaces nothing."""
    import json

    from perimeter_nodes.core.errors import InputError
    from perimeter_nodes.core.perimeter.tracking import TrackedPerimeter
    from perimeter_nodes.core.state import StateError
    from perimeter_nodes.ros import perimeter_estimator
    nodes, _ = ros_graph
    estimator = nodes['PerimeterEstimatorNode']
    square = {'polygon': [[0, 0], [4, 0], [4, 3], [0, 3]], 'stamp_ns': 5,
              'walls': [{'n_points': 10, 'observed_length_m': 3.0, 'measured': True, 'last_update_ns': 5,
                         'fit_length_m': 3.0}] * 4,
              'corners': [{'n_points': 3, 'measured': True, 'last_update_ns': 5}] * 4}
    tracked = TrackedPerimeter.from_json(square)
    published = []
    for pub in (estimator.polygon_pub, estimator.marker_pub, estimator.grid_pub):
        monkeypatch.setattr(pub, 'publish', lambda raw, pub=pub: published.append(pub.topic_name))

    def no_grid(*args, **kwargs):
        raise InputError('grid refused')
    monkeypatch.setattr(perimeter_estimator, 'polygon_to_grid', no_grid)
    with pytest.raises(InputError, match='grid refused'):
        estimator._publish(tracked, None, 5)
    assert published == [] and estimator.counters['polygons_out'] == 0
    path = tmp_path / 'perimeter.json'
    path.write_text(json.dumps({'format': perimeter_estimator.STATE_FORMAT, **square}))
    before = estimator.tracked
    with pytest.raises(StateError, match='cannot be published'):
        estimator._load(path)
    assert estimator.tracked is before and published == []
