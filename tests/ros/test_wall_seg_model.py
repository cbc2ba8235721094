"""wall_seg with the network: loads the shipped PSPNet, or falls back to geometry and says so."""
import pytest
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


def test_gated_segmenter_loads_the_shipped_model(context):
    from perimeter_nodes.ros.wall_seg import WallSegNode
    node = WallSegNode(context=context, parameter_overrides=[Parameter('segmenter', value='gated')])
    try:
        assert node.labeller.network is not None and node.diagnostic_values['model'] == 'pspnet_r18'
    finally:
        node.destroy_node()


def test_missing_model_falls_back_to_geometry(context, tmp_path, monkeypatch):
    from perimeter_nodes.core.segmentation.weights import MODELS_DIR_ENV
    from perimeter_nodes.ros.wall_seg import WallSegNode
    monkeypatch.setenv(MODELS_DIR_ENV, str(tmp_path))
    node = WallSegNode(context=context, parameter_overrides=[Parameter('segmenter', value='gated')])
    try:
        assert node.labeller.network is None and node.diagnostic_values['model'] == 'geometric (fallback)'
        assert 'using the geometric labeller' in node.status_message
    finally:
        node.destroy_node()


def test_auto_segmenter_uses_the_network_only_while_the_camera_publishes_no_depth(context):
    import time

    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from perimeter_nodes.ros.wall_seg import WallSegNode
    node = WallSegNode(context=context)
    camera = Node('rgbd_camera', context=context)
    try:
        assert node.mode == 'auto' and node.labeller.network is not None   # the default loads the model
        # nobody publishes camera depth: RGB-only, the network labels each image with its pose alone
        assert node._labeller_in_use() == 'network'
        assert node._matcher().streams == ('image', 'pose') and node._wants_image()
        camera.create_publisher(Image, '/camera/depth/image_raw', 1)
        deadline = time.monotonic() + 10.0
        while node._labeller_in_use() == 'network' and time.monotonic() < deadline:
            time.sleep(0.05)
        assert node._labeller_in_use() == 'geometric'             # an RGB-D camera: geometric labels
        assert not node._wants_image()
    finally:
        camera.destroy_node()
        node.destroy_node()
