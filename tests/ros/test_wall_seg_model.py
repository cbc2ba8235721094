"""wall_seg with the network: loads the shipped PSPNet, or falls back to geometry and says so."""
import pytest
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


def test_gated_segmenter_loads_the_shipped_model(context):
    from perimeter_nodes.ros.wall_seg import WallSegNode
    node = WallSegNode(context=context, parameter_overrides=[Parameter('segmenter', value='gated')])
    try:
        assert node.network is not None and node.diagnostic_values['model'] == 'pspnet_r18'
    finally:
        node.destroy_node()


def test_missing_model_falls_back_to_geometry(context, tmp_path, monkeypatch):
    from perimeter_nodes.core.segmentation.weights import MODELS_DIR_ENV
    from perimeter_nodes.ros.wall_seg import WallSegNode
    monkeypatch.setenv(MODELS_DIR_ENV, str(tmp_path))
    node = WallSegNode(context=context, parameter_overrides=[Parameter('segmenter', value='gated')])
    try:
        assert node.network is None and node.diagnostic_values['model'] == 'geometric (fallback)'
        assert 'using the geometric labeller' in node.status_message
    finally:
        node.destroy_node()
