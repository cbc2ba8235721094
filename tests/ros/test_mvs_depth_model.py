"""mvs_depth's depth method: the network of models/ when it loads, else classical MVS, said in diagnostics."""
import pytest
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


def _node(context, **params):
    from perimeter_nodes.ros.mvs_depth import MvsDepthNode
    return MvsDepthNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_network_model_is_loaded_on_configure(context, tmp_path, monkeypatch):
    from perimeter_nodes.core.depth.network import MVDepthNet, MVDepthNetConfig
    from perimeter_nodes.core.weights import MODELS_DIR_ENV, save_model
    tiny = MVDepthNetConfig(n_planes=8, base_channels=4, working_width=40)
    save_model(MVDepthNet(tiny).eval(), 'tiny', tmp_path, tiny.as_dict(), command='test', seed=0)
    monkeypatch.setenv(MODELS_DIR_ENV, str(tmp_path))
    node = _node(context, mvs_method='network', model_name='tiny')
    try:
        assert node.stereo.config.method == 'network' and node.diagnostic_values['depth_method'] == 'network (tiny)'
    finally:
        node.destroy_node()


def test_missing_model_falls_back_to_classical(context, tmp_path, monkeypatch):
    from perimeter_nodes.core.weights import MODELS_DIR_ENV
    monkeypatch.setenv(MODELS_DIR_ENV, str(tmp_path))
    node = _node(context, mvs_method='network')
    try:
        assert node.diagnostic_values['depth_method'] == 'classical (fallback)'
        assert 'using classical multi-view stereo' in node.status_message and 'not found' in node.status_message
    finally:
        node.destroy_node()
    node = _node(context, mvs_method='classical')
    try:
        assert node.diagnostic_values['depth_method'] == 'classical' and node.status_message == 'ok'
    finally:
        node.destroy_node()


def test_auto_mode_waits_for_sensor_depth_only_while_the_depth_topic_has_a_publisher(context):
    # An RGB-only camera (nobody publishes depth) gets multi-view stereo from its first frame; the
    # grace period that waits for a first depth image applies only when a depth publisher exists.
    import time

    import numpy as np
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    rgb_hw3 = np.zeros((24, 32, 3), np.uint8)
    node = _node(context)
    try:
        node._on_image(1_000, rgb_hw3)
        assert node.mvs.pending() == 1 and node.rgbd.pending() == 0
    finally:
        node.destroy_node()
    node = _node(context)
    camera = Node('rgbd_camera', context=context)
    try:
        camera.create_publisher(Image, '/camera/depth/image_raw', 1)
        deadline = time.monotonic() + 10.0
        while node.count_publishers('/camera/depth/image_raw') == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        node._on_image(1_000, rgb_hw3)
        assert node.rgbd.pending() == 1 and node.mvs.pending() == 0     # waits for the depth image
    finally:
        camera.destroy_node()
        node.destroy_node()


def test_classical_parameters_reach_the_depth_path(context):
    # Both threshold sets (docs/pipeline.md, "The image noise decides the classical thresholds") are parameters.
    from perimeter_nodes.core.depth.classical import ClassicalConfig
    values = dict(min_confidence=0.05, aggregation_radius_px=16, aggregation_eps=0.2, texture_std_full=0.018,
                  low_noise_sigma=0.005, low_noise_min_confidence=0.03, low_noise_aggregation_radius_px=24,
                  low_noise_aggregation_eps=0.25, low_noise_texture_std_full=0.012)
    node = _node(context, **values)
    try:
        assert node.mvs_config == ClassicalConfig(**values)
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match='aggregation_radius_px'):
        _node(context, aggregation_radius_px=-1)


def test_the_head_admits_a_window_of_frames_skips_whole_ones_while_busy_and_sends_depth_at_fusion_size(context):
    # Sensor depth: frames 1 and 2 go in; 3 waits and is replaced by 4 (3 skipped_busy); 4 goes in
    # when tsdf_fuser reports the end of 1. The published depth is at fusion_width_px, the colour
    # image's aspect.
    import numpy as np

    from perimeter_nodes.core.io import messages
    from perimeter_nodes.core.types import Intrinsics
    from perimeter_nodes.ros.base import FrameStatus
    node = _node(context, depth_source='sensor', max_frames_in_flight=2, fusion_width_px=32)
    published, statuses = [], []
    node.pub.publish = lambda raw: published.append(messages.image_to_depth(messages.deserialize(raw, messages.IMAGE)))
    node.frame_done = lambda stamp_ns, status: statuses.append((stamp_ns, status))
    node.inputs.intrinsics = Intrinsics(50.0, 50.0, 31.5, 23.5, 64, 48)
    rgb_hw3, depth_hw = np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 2.0, np.float32)

    def end(stamp_ns, node_status='tsdf_fuser:fused'):
        node._on_frame_done(messages.serialize(messages.make_header(stamp_ns, node_status)))

    try:
        for stamp in (1, 2, 3, 4):
            node._on_image(stamp, rgb_hw3)
            node._on_depth(stamp, depth_hw)
        assert len(published) == 2 and statuses == [(3, FrameStatus.SKIPPED_BUSY)]
        assert published[0].shape == (24, 32) and np.all(published[0] == 2.0)
        end(2, 'mvs_depth:depth_done')      # not an end
        assert len(published) == 2
        end(1)
        assert len(published) == 3 and node.gate.in_flight == 2
    finally:
        node.destroy_node()
