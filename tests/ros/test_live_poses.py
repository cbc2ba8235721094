"""A live graph (`perimeter launch`) fed the camera pose the way robots publish it: as
nav_msgs/Odometry or geometry_msgs/PoseWithCovarianceStamped on the robot's own topic, or only on
/tf and /tf_static (map -> odom -> camera link -> optical frame, TF at its own rate and stamps)."""
import time

import numpy as np
import pytest
from live_support import RATE_HZ, bag_topics, estimator_caught_up, launched, small_room

from perimeter_nodes.core.evaluation.metrics import polygon_iou
from perimeter_nodes.core.io import messages
from perimeter_nodes.core.io import topics as contract
from perimeter_nodes.core.synthetic.recording import LINK_T_OPTICAL
from perimeter_nodes.launch.params import load_params, write_params

pytestmark = pytest.mark.ros


def _map_T_odom(i: int) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = (0.4 + 0.002 * i, -0.3)         # a localiser's correction that keeps moving
    return T


def _pose_messages(kind: str, stamp_ns: int, world_T_cam: np.ndarray, camera_frame: str, i: int) -> list:
    """(topic, message) of one frame's pose in the robot's form."""
    if kind == 'Odometry':
        return [('/robot/odom', messages.matrix_to_odometry(world_T_cam, stamp_ns, 'map', camera_frame))]
    if kind == 'PoseWithCovarianceStamped':
        return [('/robot/pose', messages.matrix_to_pose_with_covariance(world_T_cam, stamp_ns, 'map'))]
    odom_T_link = np.linalg.inv(_map_T_odom(i)) @ world_T_cam @ np.linalg.inv(LINK_T_OPTICAL)
    tf_stamp = stamp_ns - 4_000_000             # TF stamped off the images, interpolated to them
    return [('/tf', messages.transforms_to_tf([('map', 'odom', tf_stamp, _map_T_odom(i)),
                                               ('odom', 'camera_link', tf_stamp, odom_T_link)]))]


@pytest.mark.parametrize('kind', ['Odometry', 'PoseWithCovarianceStamped', 'tf'])
def test_a_live_graph_takes_the_pose_as_robots_publish_it(tmp_path, kind):
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from tf2_msgs.msg import TFMessage

    from perimeter_nodes.ros.qos import latched_qos, sensor_qos
    bag, gt_n2 = small_room(tmp_path, 'L', 41)
    camera, topics = bag_topics(bag)
    frames = list(camera.frames())
    camera_frame = messages.deserialize(frames[0].messages[2][2], frames[0].messages[2][1]).header.frame_id
    common = {'Odometry': {'pose_topic': '/robot/odom', 'pose_type': 'Odometry'},
              'PoseWithCovarianceStamped': {'pose_topic': '/robot/pose', 'pose_type': 'PoseWithCovarianceStamped'},
              'tf': {'pose_source': 'tf'}}[kind]
    params = write_params(load_params(), tmp_path / 'params.yaml', common=common)
    inputs = [t for t in topics if t != contract.POSE]
    pose_type = {'Odometry': Odometry, 'PoseWithCovarianceStamped': PoseWithCovarianceStamped, 'tf': TFMessage}[kind]
    with launched(tmp_path, inputs, params) as (graph, live):
        player = live.player
        pose_topic = {'Odometry': '/robot/odom', 'PoseWithCovarianceStamped': '/robot/pose', 'tf': '/tf'}[kind]
        pose_pub = player.create_publisher(pose_type, pose_topic, sensor_qos('reliable', 100))
        if kind == 'tf':
            static = player.create_publisher(TFMessage, '/tf_static', latched_qos(10))
            static.publish(messages.serialize(messages.transforms_to_tf(
                [('camera_link', camera_frame, 0, LINK_T_OPTICAL)])))
        assert player.wait_until(lambda: pose_pub.get_subscription_count() >= 3, 30)
        time.sleep(0.5)
        period_s = 1.0 / RATE_HZ
        for i, frame in enumerate(frames):
            start = time.monotonic()
            pose_msg = messages.deserialize(frame.messages[0][2], frame.messages[0][1])
            for _, msg in _pose_messages(kind, frame.stamp_ns, messages.pose_to_matrix(pose_msg), camera_frame, i):
                pose_pub.publish(messages.serialize(msg))
            for topic, _, raw in frame.messages[1:]:
                player.publish(topic, raw)
            player.mark_published(frame.stamp_ns)
            time.sleep(max(0.0, period_s - (time.monotonic() - start)))
        assert estimator_caught_up(live)
        final = live.latest_polygon()
        assert final is not None and polygon_iou(final, gt_n2) >= 0.85
        fused = player.outputs.ack_counts[('tsdf_fuser', 'fused')]
        assert fused >= 0.8 * len(frames), fused
        assert graph.restarts() == 0


def test_the_realsense_overlay_points_every_node_at_the_driver(tmp_path):
    """config/realsense.yaml after config/perimeter.yaml (`perimeter launch --params A --params B`):
    `/**` reaches every node, the later file wins, and the pose comes from TF."""
    import rclpy

    from perimeter_nodes.launch.params import default_params_path
    from perimeter_nodes.ros.mvs_depth import MvsDepthNode
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    from perimeter_nodes.launch.supervisor import node_argv
    base = default_params_path()
    overlay = base.with_name('realsense.yaml')
    argv = node_argv('mvs_depth', [base, overlay])
    ros_args = argv[argv.index('--ros-args'):]
    assert ros_args == ['--ros-args', '--params-file', str(base), '--params-file', str(overlay)]
    context = rclpy.Context()
    rclpy.init(args=ros_args, context=context)
    try:
        for cls in (MvsDepthNode, TsdfFuserNode):
            node = cls(context=context)
            assert node.get_parameter('camera_info_topic').value == '/camera/camera/color/camera_info'
            assert node.get_parameter('pose_source').value == 'tf' and node.inputs.tf is not None
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
