"""Graph nodes as lifecycle nodes: autostart, configure/cleanup hooks (wall_seg's network), inactive
nodes drop and count, diagnostics report the state; parameter validation; QoS from the params file;
the supervisor's lifecycle client."""
import random
import threading

import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from perimeter_nodes.core.errors import ModelError
from perimeter_nodes.core.io import messages as m
from perimeter_nodes.core.types import Intrinsics

pytestmark = pytest.mark.ros
SUCCESS_LABEL = "transition_success"


@pytest.fixture
def make_context():
    """make_context(args=None) -> an initialised rclpy context, shut down after the test."""
    import rclpy
    contexts = []

    def make(args=None):
        ctx = rclpy.Context()
        rclpy.init(args=args, context=ctx)
        contexts.append(ctx)
        return ctx
    yield make
    for ctx in contexts:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def spin():
    """spin(context, *nodes): spin the nodes in a background executor until the test ends."""
    from rclpy.executors import MultiThreadedExecutor
    running = []

    def start(context, *nodes):
        executor = MultiThreadedExecutor(num_threads=2, context=context)
        for n in nodes:
            executor.add_node(n)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        running.append((executor, nodes))
    yield start
    for executor, nodes in running:
        executor.shutdown(timeout_sec=5)
        for n in nodes:
            n.destroy_node()


def diagnostics_of(node):
    """The node's next /diagnostics status, built as the timer would publish it."""
    sent = []
    node._diag_pub.publish = sent.append
    try:
        node.publish_diagnostics()
    finally:
        del node._diag_pub.publish
    status = m.deserialize(sent[0], m.DIAGNOSTIC_ARRAY).status[0]
    return status.level, status.message, {kv.key: kv.value for kv in status.values}


def level_of(level):
    return int.from_bytes(level, 'little') if isinstance(level, (bytes, bytearray)) else int(level)


def test_configure_loads_the_network_and_cleanup_releases_it(make_context):
    from perimeter_nodes.ros.wall_seg import WallSegNode
    ctx = make_context()
    node = WallSegNode(context=ctx, parameter_overrides=[Parameter('autostart', value=False),
                                                         Parameter('segmenter', value='gated')])
    try:
        assert node.lifecycle_state == 'unconfigured' and node.labeller is None and not node.is_active
        level, message, values = diagnostics_of(node)
        assert values['lifecycle_state'] == 'unconfigured' and level_of(level) == 1 and 'not processing' in message
        assert node.trigger_configure().to_label() == SUCCESS_LABEL
        assert node.lifecycle_state == 'inactive' and node.labeller.network is not None
        assert node.diagnostic_values['model'] == 'pspnet_r18'
        assert node.trigger_activate().to_label() == SUCCESS_LABEL and node.is_active
        level, message, values = diagnostics_of(node)
        assert values['lifecycle_state'] == 'active' and level_of(level) == 0 and message == 'ok'
        assert node.trigger_deactivate().to_label() == SUCCESS_LABEL and not node.is_active
        assert node.trigger_cleanup().to_label() == SUCCESS_LABEL
        assert node.lifecycle_state == 'unconfigured' and node.labeller is None
    finally:
        node.destroy_node()


def test_inactive_node_drops_and_counts_then_processes_once_active(make_context, spin, wait_for):
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from sensor_msgs.msg import CameraInfo, Image

    from perimeter_nodes.ros.qos import sensor_qos, stream_qos
    from perimeter_nodes.ros.wall_seg import WallSegNode
    ctx = make_context()
    node = WallSegNode(context=ctx, parameter_overrides=[Parameter('autostart', value=False),
                                                         Parameter('sensor_qos_reliability', value='reliable'),
                                                         Parameter('segmenter', value='geometric')])  # no image sent
    tester = Node('lifecycle_tester', context=ctx)
    pubs = {'info': tester.create_publisher(CameraInfo, '/camera/camera_info', sensor_qos('reliable', 10)),
            'pose': tester.create_publisher(PoseStamped, '/camera/pose', sensor_qos('reliable', 10)),
            'depth': tester.create_publisher(Image, '/perimeter/depth', stream_qos())}
    labels = []
    tester.create_subscription(Image, '/perimeter/labels', labels.append, stream_qos(), raw=True)
    spin(ctx, node, tester)
    intr = Intrinsics(80.0, 80.0, 39.5, 29.5, 80, 60)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float), [0, 0, 1.5]

    def send_frame(stamp_ns):
        pubs['info'].publish(m.serialize(m.intrinsics_to_camera_info(intr, stamp_ns, 'cam')))
        pubs['pose'].publish(m.serialize(m.matrix_to_pose(T, stamp_ns)))
        pubs['depth'].publish(m.serialize(m.depth_to_image(np.full((60, 80), 3.0, np.float32), stamp_ns, 'cam')))

    # unconfigured: nothing subscribed or published (resources are made in configure)
    time.sleep(0.5)
    assert all(p.get_subscription_count() == 0 for p in pubs.values())
    assert tester.count_publishers('/perimeter/labels') == 0
    assert node.trigger_configure().to_label() == SUCCESS_LABEL
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()))
    send_frame(2_000_000_000)  # configured but inactive: dropped and counted
    assert wait_for(lambda: node.counters['inactive_dropped'] >= 3), dict(node.counters)
    assert labels == [] and node.counters['frames_out'] == 0
    assert node.trigger_activate().to_label() == SUCCESS_LABEL
    send_frame(3_000_000_000)
    assert wait_for(lambda: len(labels) == 1), dict(node.counters)
    assert node.counters['inactive_dropped'] == 3
    assert m.stamp_to_ns(m.deserialize(labels[0], m.IMAGE).header.stamp) == 3_000_000_000
    # deactivated, the lifecycle publisher publishes nothing; cleaned up, the entities are gone
    assert node.trigger_deactivate().to_label() == SUCCESS_LABEL
    node.pub.publish(labels[0])
    time.sleep(0.5)
    assert len(labels) == 1
    assert node.trigger_cleanup().to_label() == SUCCESS_LABEL
    assert wait_for(lambda: all(p.get_subscription_count() == 0 for p in pubs.values()))
    assert wait_for(lambda: tester.count_publishers('/perimeter/labels') == 0)


def test_failed_configure_leaves_the_node_unconfigured_with_the_reason(make_context):
    from perimeter_nodes.ros.base import GraphNode

    class Broken(GraphNode):
        def __init__(self, **kwargs):
            super().__init__('broken', **kwargs)

        def configure_resources(self):
            raise ModelError('models/x.pt is missing: run `perimeter train-x`')

    ctx = make_context()
    node = Broken(context=ctx, parameter_overrides=[Parameter('autostart', value=False)])
    try:
        assert node.trigger_configure().to_label() == 'transition_failure'
        assert node.lifecycle_state == 'unconfigured'
        level, message, values = diagnostics_of(node)
        assert level_of(level) == 2 and 'configure failed: models/x.pt is missing' in message
    finally:
        node.destroy_node()
    with pytest.raises(RuntimeError, match='broken could not configure at start: .*perimeter train-x'):
        Broken(context=ctx)


def test_a_destroyed_node_publishes_nothing_more(make_context):
    """A callback still running while the node is destroyed (test teardown, Ctrl-C) must not fail with
    rclpy's InvalidHandle on the destroyed publishers: it is dropped quietly."""
    from perimeter_nodes.ros.base import GraphNode

    ctx = make_context()
    node = GraphNode('doomed', context=ctx)
    handled = []
    from sensor_msgs.msg import Image
    guarded = node.subscribe(Image, '/doomed/in', handled.append, 10).callback
    node.destroy_node()
    node.frame_done(1_000_000_000, 'done')
    node.publish_diagnostics()
    guarded(b'raw')
    assert handled == [] and node.counters['callback_error'] == 0 and not node.is_active


def test_parameters_are_checked_against_ranges_and_choices(make_context):
    from perimeter_nodes.ros.wall_seg import WallSegNode
    ctx = make_context()
    node = WallSegNode(context=ctx)
    try:
        assert node.lifecycle_state == 'active'  # autostart
        desc = node.describe_parameter('vertical_max_abs_nz')
        assert desc.description and desc.floating_point_range[0].to_value == 1.0
        [res] = node.set_parameters([Parameter('torch_threads', value=0)])     # read on configure: writable
        assert not res.successful and 'out of range' in res.reason
        [res] = node.set_parameters([Parameter('torch_threads', value=2)])
        assert res.successful
        # read when the node is made: a runtime change would be ignored, so it is refused
        for name, value in (('vertical_max_abs_nz', 0.3), ('segmenter', 'geometric'), ('output_topic', '/x')):
            [res] = node.set_parameters([Parameter(name, value=value)])
            assert not res.successful and 'read-only' in res.reason, (name, res.reason)
            assert node.describe_parameter(name).read_only
        assert node.get_parameter('vertical_max_abs_nz').value != 0.3
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match=r'wall_seg: parameter vertical_max_abs_nz .* out of range.*'
                                         r'allowed: \[0.0, 1.0\]'):
        WallSegNode(context=ctx, parameter_overrides=[Parameter('vertical_max_abs_nz', value=2.0)])
    with pytest.raises(ValueError, match='wall_min_height_m .*decimal point'):
        WallSegNode(context=ctx, parameter_overrides=[Parameter('wall_min_height_m', value=1)])
    with pytest.raises(ValueError, match="segmenter must be one of"):
        WallSegNode(context=ctx, parameter_overrides=[Parameter('segmenter', value='magic')])


def _params_with_qos(tmp_path, wall_seg_qos):
    from perimeter_nodes.launch.params import default_params_path, load_params, write_params
    return write_params(load_params(default_params_path()), tmp_path / 'params.yaml',
                        overrides={'wall_seg': {'qos_overrides': wall_seg_qos}})


def test_qos_overridden_from_the_params_file(make_context, tmp_path, wait_for):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from perimeter_nodes.ros.wall_seg import WallSegNode
    params = _params_with_qos(tmp_path, {
        '/perimeter/labels': {'publisher': {'reliability': 'best_effort', 'durability': 'volatile', 'depth': 3}},
        '/perimeter/depth': {'subscription': {'reliability': 'best_effort', 'depth': 2}}})
    ctx = make_context(['--ros-args', '--params-file', str(params)])
    node = WallSegNode(context=ctx)
    try:
        def info(get, topic):
            found = [i for i in get(topic) if i.node_name == 'wall_seg']
            return found[0].qos_profile if found else None
        assert wait_for(lambda: info(node.get_publishers_info_by_topic, '/perimeter/labels') is not None)
        labels = info(node.get_publishers_info_by_topic, '/perimeter/labels')
        assert labels.reliability == ReliabilityPolicy.BEST_EFFORT and labels.durability == DurabilityPolicy.VOLATILE
        assert node.pub.qos_profile.depth == 3
        assert node.get_parameter('qos_overrides./perimeter/labels.publisher.reliability').value == 'best_effort'
        assert wait_for(lambda: info(node.get_subscriptions_info_by_topic, '/perimeter/depth') is not None)
        depth = info(node.get_subscriptions_info_by_topic, '/perimeter/depth')
        assert depth.reliability == ReliabilityPolicy.BEST_EFFORT
        # topics without an override keep the named profiles
        done = info(node.get_publishers_info_by_topic, '/perimeter/frame_done')
        assert done.reliability == ReliabilityPolicy.RELIABLE and done.durability == DurabilityPolicy.TRANSIENT_LOCAL
    finally:
        node.destroy_node()


def test_bad_qos_override_is_a_clear_error(make_context, tmp_path):
    from perimeter_nodes.ros.wall_seg import WallSegNode
    params = _params_with_qos(tmp_path, {'/perimeter/labels': {'publisher': {'reliability': 'sometimes'}}})
    ctx = make_context(['--ros-args', '--params-file', str(params)])
    # the publisher is made on configure, which the node's autostart runs
    with pytest.raises(RuntimeError, match=r'could not configure at start: .*bad qos_overrides\./perimeter/labels\.'
                                           r'publisher .*reliable or best_effort'):
        WallSegNode(context=ctx)


def test_lifecycle_manager_brings_a_waiting_node_up(make_context, spin, wait_for, monkeypatch):
    # A domain of its own: the earlier tests' wall_seg nodes (other contexts of this process, shut
    # down but possibly still known to DDS) must not answer, or fail to answer, for this one; in two
    # full suite runs of 2026-12-18 the manager's calls to /wall_seg/get_state went unanswered for 20 s.
    monkeypatch.setenv('ROS_DOMAIN_ID', str(random.randint(101, 200)))
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rclpy.node import Node

    from perimeter_nodes.ros.wall_seg import WallSegNode
    from perimeter_nodes.launch.supervisor import LifecycleError, LifecycleManager
    ctx = make_context()
    node = WallSegNode(context=ctx, parameter_overrides=[Parameter('autostart', value=False)])
    tester = Node('lifecycle_tester', context=ctx)
    spin(ctx, node, tester)
    # a transition the state does not have is refused, and the node keeps serving
    client = tester.create_client(ChangeState, '/wall_seg/change_state')
    assert client.wait_for_service(timeout_sec=20)
    future = client.call_async(ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
    assert wait_for(future.done) and future.result().success is False
    assert node.counters['invalid_transition'] == 1
    manager = LifecycleManager(startup_timeout_s=20, transition_timeout_s=20)
    try:
        assert manager.state('wall_seg') == 'unconfigured'
        manager.bring_up('wall_seg')
        assert node.is_active and manager.state('wall_seg') == 'active'
        manager.bring_up('wall_seg')  # already active: nothing to do
        with pytest.raises(LifecycleError, match='/nobody/get_state did not appear within 1 s'):
            manager.state('nobody', timeout_s=1)
        with pytest.raises(LifecycleError, match='stop asked'):
            manager.bring_up('nobody', abort=lambda: 'stop asked')
    finally:
        manager.close()


def test_the_qos_example_of_the_params_file_works_when_uncommented(make_context, tmp_path):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from perimeter_nodes.launch.params import default_params_path
    from perimeter_nodes.ros.wall_seg import WallSegNode
    lines = default_params_path().read_text().splitlines()
    start = lines.index('wall_seg:')
    at = next(i for i in range(start, len(lines)) if lines[i].strip() == '# qos_overrides:')
    for i in range(at, at + 3):  # qos_overrides: / topic: / publisher: {...}
        lines[i] = lines[i].replace('# ', '', 1)
    (tmp_path / 'params.yaml').write_text('\n'.join(lines))
    ctx = make_context(['--ros-args', '--params-file', str(tmp_path / 'params.yaml')])
    node = WallSegNode(context=ctx)
    try:
        assert node.get_parameter('qos_overrides./perimeter/labels.publisher.depth').value == 10
        q = node.pub.qos_profile
        assert (q.reliability, q.durability, q.depth) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL,
                                                          10)
    finally:
        node.destroy_node()


def test_timers_publish_nothing_while_inactive(make_context, monkeypatch):
    """A cloud the estimator queued (publish_period_s > 0) and a fuser map that moved wait while the
    nodes are inactive: deactivation gates the timers' publishing too, not only the subscriptions."""
    from perimeter_nodes.ros.perimeter_estimator import PerimeterEstimatorNode
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    ctx = make_context()
    estimator = PerimeterEstimatorNode(context=ctx, parameter_overrides=[Parameter('publish_period_s', value=0.5)])
    fuser = TsdfFuserNode(context=ctx)
    try:
        processed, published = [], []
        monkeypatch.setattr(estimator, '_process', processed.append)
        monkeypatch.setattr(fuser, 'publish_wall_points', lambda: published.append(1) or 0)
        for node in (estimator, fuser):
            assert node.trigger_deactivate().to_label() == SUCCESS_LABEL and not node.is_active
        estimator._pending = b'a queued cloud'
        fuser.map.revision += 1
        estimator._process_pending()
        fuser._publish_if_new()
        assert processed == [] and published == [] and estimator._pending == b'a queued cloud'
        for node in (estimator, fuser):
            assert node.trigger_activate().to_label() == SUCCESS_LABEL
        estimator._process_pending()
        fuser._publish_if_new()
        assert processed == [b'a queued cloud'] and published == [1]
    finally:
        estimator.destroy_node()
        fuser.destroy_node()


def test_the_harness_keeps_bounded_frame_records_over_a_long_stream(make_context):
    """`perimeter stream` runs for hours: the player keeps the statuses of the latest frames by
    stamp and only counts the older ones."""
    from perimeter_nodes.ros.base import FRAME_DONE_TOPIC
    from perimeter_nodes.harness.player import DONE_KEPT, ReplayNode
    ctx = make_context()
    player = ReplayNode([], context=ctx)
    try:
        n = DONE_KEPT + 500
        for i in range(n):
            for node, status in (('tsdf_fuser', 'fused' if i % 10 else 'dropped'), ('perimeter_estimator', 'failed')):
                header = m.make_header(1_000_000_000 + i * 66_000_000, f'{node}:{status}')
                player._on_output(FRAME_DONE_TOPIC, m.HEADER, m.serialize(header))
        assert len(player.done) == DONE_KEPT and len(player.outputs.estimator_failures) == DONE_KEPT
        counts = player.status_counts()
        assert counts['tsdf_fuser:fused'] + counts['tsdf_fuser:dropped'] == n
        assert counts['tsdf_fuser:dropped'] == (n + 9) // 10
    finally:
        player.destroy_node()
