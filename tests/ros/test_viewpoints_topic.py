"""/perimeter/viewpoints: the fuser publishes its keyframes' camera centres with each wall cloud,
and the estimator keeps the room around them."""
import numpy as np
import pytest
from rclpy.parameter import Parameter


def _rectangle_missing_its_right_wall(rng):
    """Wall points (n, 3) of a 6 x 4 m room of which only x < 3 m was measured."""
    segments = [((0, 0), (3.0, 0)), ((0, 4.0), (3.0, 4.0)), ((0, 0), (0, 4.0))]
    chunks = []
    for a, b in segments:
        xy_n2 = np.asarray(a) + rng.random((1200, 1)) * (np.asarray(b) - np.asarray(a))
        chunks.append(np.column_stack([xy_n2, rng.uniform(0.0, 2.5, 1200)]))
    return np.concatenate(chunks) + rng.normal(0.0, 0.01, (3600, 3))


def test_the_estimator_keeps_the_room_around_the_published_viewpoints(context):
    from perimeter_nodes.core.io import messages
    from perimeter_nodes.ros.perimeter_estimator import PerimeterEstimatorNode
    cloud_raw = messages.serialize(messages.points_to_cloud(_rectangle_missing_its_right_wall(
        np.random.default_rng(0)), 1, 'map'))
    path_n3 = np.column_stack([np.linspace(1.0, 5.0, 20), np.full(20, 2.0), np.full(20, 1.5)])
    node = PerimeterEstimatorNode(context=context, parameter_overrides=[Parameter('n_trials', value=3)])
    published_markers = []
    node.marker_pub.publish = published_markers.append
    try:
        node._process(cloud_raw)
        assert node.polygon_n2[:, 0].max() < 3.3                  # no viewpoints yet: closed where the points end
        node._on_viewpoints(b'\x00\x01 not a cloud')
        assert node.counters['bad_viewpoints'] == 1 and node.viewpoints_n2 is None
        node._on_viewpoints(messages.serialize(messages.points_to_cloud(path_n3, 2, 'map')))
        assert node.diagnostic_values['viewpoints'] == '20'
        node._process(cloud_raw)
        assert node.polygon_n2[:, 0].max() == pytest.approx(5.0 + node.config.viewpoint_clearance_m, abs=0.08)
        drawn = [mk for mk in messages.deserialize(published_markers[-1], messages.MARKER_ARRAY).markers
                 if mk.ns == 'viewpoints']
        assert len(drawn) == 1 and len(drawn[0].points) == 20       # the path is drawn with the polygon
        node._on_viewpoints(messages.serialize(messages.points_to_cloud(np.zeros((0, 3)), 3, 'map')))   # reset
        assert node.viewpoints_n2 is None
    finally:
        node.destroy_node()


def test_the_fuser_publishes_its_keyframes_camera_centres_with_the_wall_cloud(context):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import PointCloud2

    from perimeter_nodes.core.io import messages
    from perimeter_nodes.core.sync import Matched
    from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
    from perimeter_nodes.ros.qos import latched_qos
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    sequence = generate(SynthConfig(seed=7, kind='rectangle', n_frames=40, noise=False))
    node = TsdfFuserNode(context=context)
    listener = Node('viewpoints_listener', context=context)
    received = []
    listener.create_subscription(PointCloud2, '/perimeter/viewpoints', received.append, latched_qos(), raw=True)
    try:
        node.inputs.intrinsics = sequence.intrinsics
        for index in range(0, 40, 4):
            view = sequence.render_frame(index)
            node._fuse(Matched(int(sequence.stamps_ns[index]), {'depth': view.depth_hw, 'labels': view.labels_hw,
                                                                 'pose': sequence.poses_n44[index]}))
        node.publish_wall_points()
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(listener)
        for _ in range(100):
            executor.spin_once(timeout_sec=0.05)
            if received:
                break
        executor.shutdown()
        assert received, 'no /perimeter/viewpoints message arrived'
        viewpoints_n3 = messages.cloud_to_points(messages.deserialize(received[-1], messages.POINT_CLOUD2))
        np.testing.assert_allclose(viewpoints_n3, node.map.viewpoints(), atol=1e-5)   # float32 on the wire
        assert len(viewpoints_n3) == len(node.map.store) > 0
        fused_positions = sequence.poses_n44[0:40:4, :3, 3]
        assert all(np.min(np.linalg.norm(fused_positions - p, axis=1)) < 1e-5 for p in viewpoints_n3)
    finally:
        listener.destroy_node()
        node.destroy_node()
