"""Map state over DDS: ~/save, ~/load, ~/reset of tsdf_fuser and perimeter_estimator, corrupt and
missing state files, autosave and a restarted fuser that continues from it (one process)."""
import json
import threading

import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped, PoseStamped
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from shapely.geometry import Polygon
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.io import messages as m
from perimeter_nodes.core.perimeter.estimator import estimate_perimeter
from perimeter_nodes.core.synthetic.apartment import sample_apartment, sample_apartment_cloud
from perimeter_nodes.core.synthetic.render import render
from perimeter_nodes.core.synthetic.rooms import sample_floorplan
from perimeter_nodes.core.synthetic.scene import build_scene
from perimeter_nodes.core.types import Intrinsics
from perimeter_nodes.ros.qos import latched_qos, sensor_qos, stream_qos

pytestmark = pytest.mark.ros
INTR = Intrinsics(128.0, 128.0, 79.5, 59.5, 160, 120)


def look(position_3, yaw_rad, pitch_rad=-0.15):
    f = np.array([np.cos(yaw_rad) * np.cos(pitch_rad), np.sin(yaw_rad) * np.cos(pitch_rad), np.sin(pitch_rad)])
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, np.cross(f, r), f, position_3
    return T


@pytest.fixture(scope='module')
def room():
    """An L room seen from a point inside it, one view per 10 degrees: (poses, depths, labels)."""
    rng = np.random.default_rng(5)
    plan = sample_floorplan(rng, 'rectangle')
    centre = np.array(Polygon(plan.polygon_n2).representative_point().coords[0])
    scene = build_scene(plan, rng, clutter=False)
    views = []
    for yaw in np.radians(np.arange(0, 360, 10)):
        T = look(np.array([centre[0], centre[1], 1.5]), yaw)
        view = render(scene, INTR, T, np.random.default_rng(0))
        views.append((T, view.depth_hw, view.labels_hw))
    return plan, views


class Graph:
    """tsdf_fuser + perimeter_estimator + a tester node in one executor, with state in tmp_path."""

    def __init__(self, tmp_path, fuser_params=None):
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.node import Node

        self.rclpy, self.tmp_path = rclpy, tmp_path
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=3, context=self.context)
        self.fuser = self.start_fuser(fuser_params or {})
        self.estimator = self._make('PerimeterEstimatorNode', {})
        self.tester = Node('tester', context=self.context)
        self.executor.add_node(self.tester)
        qos = sensor_qos('reliable', 100)
        self.pubs = {'depth': self.tester.create_publisher(Image, '/perimeter/depth', stream_qos(100)),
                     'labels': self.tester.create_publisher(Image, '/perimeter/labels', stream_qos(100)),
                     'pose': self.tester.create_publisher(PoseStamped, '/camera/pose', qos),
                     'info': self.tester.create_publisher(CameraInfo, '/camera/camera_info', qos)}
        self.clouds, self.polygons, self.markers = [], [], []
        for topic, rtype, sink in (('/perimeter/wall_points', PointCloud2, self.clouds),
                                   ('/perimeter/polygon', PolygonStamped, self.polygons),
                                   ('/perimeter/markers', MarkerArray, self.markers)):
            self.tester.create_subscription(rtype, topic, sink.append, latched_qos(), raw=True)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _make(self, cls_name, params):
        from rclpy.parameter import Parameter

        from perimeter_nodes.ros.perimeter_estimator import PerimeterEstimatorNode
        from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
        cls = {'TsdfFuserNode': TsdfFuserNode, 'PerimeterEstimatorNode': PerimeterEstimatorNode}[cls_name]
        overrides = [Parameter(k, value=v) for k, v in {'state_dir': str(self.tmp_path / 'state'),
                                                        'sensor_qos_reliability': 'reliable',
                                                        'sensor_qos_depth': 100, **params}.items()]
        node = cls(context=self.context, parameter_overrides=overrides)
        self.executor.add_node(node)
        return node

    def start_fuser(self, params):
        self.fuser = self._make('TsdfFuserNode', params)
        return self.fuser

    def kill_fuser(self):
        self.executor.remove_node(self.fuser)
        self.fuser.destroy_node()

    def send(self, views, wait_for, first_stamp_ns=1_000_000_000):
        """Publish the views one at a time, each once the fuser has fused the one before."""
        fused = self.fuser.counters['frames_fused']
        for i, (T, depth, labels) in enumerate(views):
            assert wait_for(lambda: self.fuser.counters['frames_fused'] >= fused + i, 20.0), dict(self.fuser.counters)
            t = first_stamp_ns + i * 100_000_000
            self.pubs['info'].publish(m.serialize(m.intrinsics_to_camera_info(INTR, t, 'cam')))
            self.pubs['pose'].publish(m.serialize(m.matrix_to_pose(T, t)))
            self.pubs['labels'].publish(m.serialize(m.labels_to_image(labels, t, 'cam')))
            self.pubs['depth'].publish(m.serialize(m.depth_to_image(depth, t, 'cam')))

    def call(self, node_name, service, wait_for):
        client = self.tester.create_client(Trigger, f'/{node_name}/{service}')
        assert wait_for(client.service_is_ready, 10.0), f'/{node_name}/{service} not offered'
        future = client.call_async(Trigger.Request())
        assert wait_for(future.done, 30.0), f'/{node_name}/{service} did not answer'
        self.tester.destroy_client(client)
        return future.result()

    def last_cloud(self):
        return m.cloud_to_points(m.deserialize(self.clouds[-1], m.POINT_CLOUD2))

    def last_polygon(self):
        return m.msg_to_polygon(m.deserialize(self.polygons[-1], m.POLYGON_STAMPED))

    def close(self):
        self.executor.shutdown(timeout_sec=5)
        for n in (self.fuser, self.estimator, self.tester):
            n.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.fixture
def graph_factory(tmp_path):
    graphs = []

    def make(**fuser_params):
        graphs.append(Graph(tmp_path, fuser_params))
        return graphs[-1]
    yield make
    for g in graphs:
        g.close()


def _fused(g, wait_for, n_views):
    """Wait until the fuser fused n_views frames, flush it, and wait for the estimator's answer."""
    assert wait_for(lambda: g.fuser.counters['frames_fused'] >= n_views, 60.0), dict(g.fuser.counters)
    n_clouds = len(g.clouds)
    assert g.call('tsdf_fuser', 'flush', wait_for).success
    assert wait_for(lambda: len(g.clouds) > n_clouds, 30.0)
    _answered(g, wait_for)


def _answered(g, wait_for):
    """Wait until the estimator has processed the latest wall cloud (published or unchanged)."""
    stamp_ns = m.stamp_to_ns(m.deserialize(g.clouds[-1], m.POINT_CLOUD2).header.stamp)
    assert wait_for(lambda: g.estimator.tracked is not None and g.estimator.tracked.stamp_ns >= stamp_ns
                    and len(g.polygons) > 0, 30.0)

    def received_latest() -> bool:     # the tester's subscription may lag the estimator's own state
        published = g.estimator.polygon_n2
        received = g.last_polygon()
        return published is not None and received.shape == published.shape and np.allclose(received, published)
    assert wait_for(received_latest, 10.0)


def test_save_reset_load_and_bad_state_files(room, graph_factory, wait_for, tmp_path):
    plan, views = room
    g = graph_factory()
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in g.pubs.values()))
    g.send(views, wait_for)
    _fused(g, wait_for, len(views))
    points = g.last_cloud()
    assert evaluate_polygon(g.last_polygon(), plan.polygon_n2).iou > 0.95

    def support_texts() -> list:    # the markers go out with the polygon but may arrive after it
        return [mk.text for mk in m.deserialize(g.markers[-1], m.MARKER_ARRAY).markers
                if mk.ns == 'wall_support'] if g.markers else []
    assert wait_for(lambda: len(support_texts()) == len(g.last_polygon()), 10.0), support_texts()
    assert all(' m seen, ' in t for t in support_texts())

    res = g.call('tsdf_fuser', 'save', wait_for)
    assert res.success and (tmp_path / 'state' / 'tsdf_fuser.npz').is_file(), res.message
    n_polygons = len(g.polygons)
    assert g.call('tsdf_fuser', 'reset', wait_for).success  # empty cloud -> the estimator clears too
    assert wait_for(lambda: len(g.polygons) > n_polygons and len(g.last_polygon()) == 0)
    assert len(g.last_cloud()) == 0 and len(g.fuser.map.store) == 0 and g.estimator.tracked is None

    res = g.call('tsdf_fuser', 'load', wait_for)
    assert res.success and f'loaded {len(views)} keyframes' in res.message, res.message
    assert wait_for(lambda: len(g.last_cloud()) > 0 and len(g.last_polygon()) > 0)
    np.testing.assert_array_equal(g.last_cloud(), points)  # the same wall points
    polygon = g.last_polygon()  # a fresh estimate of them (nothing held after the reset)
    np.testing.assert_allclose(polygon, estimate_perimeter(points).polygon_n2, atol=1e-5)

    # The rooms of a flat's wall cloud (this room's walls are too low for rooms), saved with the perimeter.
    flat = sample_apartment(np.random.default_rng(3))
    g.estimator._update_rooms(sample_apartment_cloud(flat, np.random.default_rng(4), n_points=100_000).points_n3,
                              1, force=True)
    res = g.call('perimeter_estimator', 'save', wait_for)
    assert res.success and (tmp_path / 'state' / 'perimeter_estimator.json').is_file(), res.message
    saved = json.loads((tmp_path / 'state' / 'perimeter_estimator.json').read_text())
    assert len(saved['layout']['rooms']) == len(flat.rooms)
    n_polygons = len(g.polygons)
    assert g.call('perimeter_estimator', 'reset', wait_for).success
    assert wait_for(lambda: len(g.polygons) > n_polygons and len(g.last_polygon()) == 0)
    assert g.estimator.layout is None
    assert g.call('perimeter_estimator', 'load', wait_for).success
    assert wait_for(lambda: len(g.last_polygon()) > 0)
    np.testing.assert_allclose(g.last_polygon(), polygon, atol=1e-6)
    assert [r.id for r in g.estimator.layout.rooms] == [r['id'] for r in saved['layout']['rooms']]

    (tmp_path / 'state' / 'tsdf_fuser.npz').write_bytes(b'PK\x03\x04 not really a zip')
    (tmp_path / 'state' / 'perimeter_estimator.json').write_text('{"format": "perimeter-estimate-1", "polygon": 3}')
    for node in ('tsdf_fuser', 'perimeter_estimator'):
        res = g.call(node, 'load', wait_for)
        assert not res.success and ('corrupt' in res.message or 'not a saved perimeter' in res.message), res.message
        (tmp_path / 'state' / ('tsdf_fuser.npz' if node == 'tsdf_fuser' else 'perimeter_estimator.json')).unlink()
        res = g.call(node, 'load', wait_for)
        assert not res.success and 'no saved state' in res.message, res.message
    assert len(g.fuser.map.store) == len(views)  # failed loads left the map as it was
    assert g.call('tsdf_fuser', 'flush', wait_for).success  # and the nodes still serve


def test_autosave_then_a_restarted_fuser_continues_from_it(room, graph_factory, wait_for):
    plan, views = room
    params = {'autosave_period_s': 0.2, 'load_on_start': True}
    g = graph_factory(**params)
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in g.pubs.values()))
    half = len(views) // 2
    g.send(views[:half], wait_for)
    assert wait_for(lambda: g.fuser.counters['frames_fused'] >= half, 60.0)
    revision = g.fuser.fusion.revision
    assert wait_for(lambda: g.fuser.state_services.saved_revision == revision, 10.0)  # autosaved
    before = g.fuser.fusion.wall_points()
    g.kill_fuser()  # as if killed: the supervisor starts a fresh process

    n_clouds = len(g.clouds)
    fuser = g.start_fuser(params)
    assert len(fuser.map.store) == half  # load_on_start: continues with the saved keyframes
    assert wait_for(lambda: len(g.clouds) > n_clouds, 10.0)  # and publishes them with no new frame
    np.testing.assert_array_equal(g.last_cloud(), before.astype(np.float32))
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in g.pubs.values()))
    g.send(views[half:], wait_for, first_stamp_ns=1_000_000_000 + half * 100_000_000)
    _fused(g, wait_for, len(views) - half)
    assert len(fuser.map.store) == len(views)
    assert evaluate_polygon(g.last_polygon(), plan.polygon_n2).iou > 0.95


def test_a_failing_autosave_is_an_error_in_diagnostics_until_it_works_again(room, graph_factory, wait_for, tmp_path):
    _, views = room
    blocker = tmp_path / 'not_a_folder'
    blocker.write_text('a file where the state folder should be')
    g = graph_factory(autosave_period_s=0.2, state_dir=str(blocker / 'state'))
    published = []
    real_publish = g.fuser._diag_pub.publish
    g.fuser._diag_pub.publish = lambda raw: (published.append(m.deserialize(raw, m.DIAGNOSTIC_ARRAY)), real_publish(raw))
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in g.pubs.values()))
    g.send(views[:3], wait_for)
    assert wait_for(lambda: g.fuser.counters['autosave_failed'] >= 1, 10.0), dict(g.fuser.counters)
    assert wait_for(lambda: published and published[-1].status[0].level == 2, 10.0)
    assert 'autosave' in published[-1].status[0].message and 'not_a_folder' in published[-1].status[0].message
    blocker.unlink()                             # the folder can be made now: the next autosave works
    assert wait_for(lambda: g.fuser.counters['autosaves'] >= 1, 10.0)
    assert wait_for(lambda: published[-1].status[0].level == 0, 10.0), published[-1].status[0].message
