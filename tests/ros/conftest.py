"""A live graph in this process for node tests: the four nodes and a test node in one executor."""
import threading
import time

import pytest


@pytest.fixture
def ros_graph(tmp_path):
    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node

    from perimeter_nodes.launch.params import default_params_path, load_params, write_params
    from perimeter_nodes.ros.mvs_depth import MvsDepthNode
    from perimeter_nodes.ros.perimeter_estimator import PerimeterEstimatorNode
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    from perimeter_nodes.ros.wall_seg import WallSegNode

    params = write_params(load_params(default_params_path()), tmp_path / 'params.yaml',
                          common={'sensor_qos_reliability': 'reliable', 'sensor_qos_depth': 50})
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=context)
    nodes = {cls.__name__: cls(context=context) for cls in
             (MvsDepthNode, WallSegNode, TsdfFuserNode, PerimeterEstimatorNode)}
    tester = Node('tester', context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    for n in [*nodes.values(), tester]:
        executor.add_node(n)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield nodes, tester
    executor.shutdown(timeout_sec=5)
    for n in [*nodes.values(), tester]:
        n.destroy_node()
    rclpy.try_shutdown(context=context)


@pytest.fixture
def context():
    """A private rclpy context for tests that build a node themselves."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def ros_node():
    """A plain node in its own context, spun in a background thread."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('test_observer', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node
    executor.shutdown(timeout_sec=5)
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def _wait_for(predicate, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def wait_for():
    """wait_for(predicate, timeout_s=20) -> bool: poll until the predicate holds (event-driven state)."""
    return _wait_for
