"""tsdf_fuser's wall completion: on for an RGB-only camera (auto), never with `off`, and it fills walls."""
import time

import numpy as np
from rclpy.parameter import Parameter

from perimeter_nodes.core.io import messages


def _completes(node) -> bool:
    node._camera_depth()
    node._update_diagnostics()
    return node.fusion.completes


def _scans(node) -> bool:
    node._camera_depth()
    node._update_diagnostics()
    return node.fusion.scans


def test_auto_completion_runs_only_while_the_camera_publishes_no_depth(context):
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    node = TsdfFuserNode(context=context)
    off = TsdfFuserNode(context=context, parameter_overrides=[Parameter('wall_completion', value='off')])
    camera = Node('rgbd_camera', context=context)
    try:
        assert _completes(node) and not _completes(off)        # nobody publishes camera depth: RGB-only
        assert node.diagnostic_values['wall_completion'] == 'on'
        camera.create_publisher(Image, '/camera/depth/image_raw', 1)
        deadline = time.monotonic() + 10.0
        while _completes(node) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _completes(node)                              # an RGB-D camera: its depth is fused as is
        assert node.diagnostic_values['wall_completion'] == 'off'
    finally:
        camera.destroy_node()
        off.destroy_node()
        node.destroy_node()


def test_completion_gives_wall_points_where_the_stereo_depth_left_the_wall_empty(context):
    from perimeter_nodes.core.sync import Matched
    from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
    from perimeter_nodes.core.types import LABEL_FLOOR
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    sequence = generate(SynthConfig(seed=7, kind='rectangle', n_frames=40, noise=False))
    nodes = {mode: TsdfFuserNode(context=context, parameter_overrides=[Parameter('wall_completion', value=mode)])
             for mode in ('on', 'off')}
    try:
        for mode, node in nodes.items():
            node.inputs.intrinsics = sequence.intrinsics
            for index in range(0, 40, 4):
                view = sequence.render_frame(index)
                floor_only_hw = np.where(view.labels_hw == LABEL_FLOOR, view.depth_hw, 0.0).astype(np.float32)
                stamp = int(sequence.stamps_ns[index])
                node._fuse(Matched(stamp, {'depth': floor_only_hw, 'labels': view.labels_hw,
                                           'pose': sequence.poses_n44[index]}))
        assert len(nodes['off'].map.wall_points()) == 0                  # no wall depth: nothing to fuse
        assert len(nodes['on'].map.wall_points()) > 1000
        assert nodes['on'].diagnostic_values['floor_z_m'] == '0.00'
    finally:
        for node in nodes.values():
            node.destroy_node()


def test_floor_scan_uses_the_floor_height_given_at_runtime_and_says_where_it_comes_from(context):
    """RGB-only frames without depth (a camera that only turns) are fused from their labels and
    pose once the floor height is known; floor_z_m changes at runtime, the other parameters do not."""
    from perimeter_nodes.core.sync import Matched
    from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    sequence = generate(SynthConfig(seed=8, kind='rectangle', n_frames=60, path_kind='spin', width=160, height=120,
                                    noise=False))
    node = TsdfFuserNode(context=context)
    done = []
    node.frame_done = lambda stamp, status: done.append(status)
    try:
        assert _scans(node) and node.diagnostic_values['floor_scan'] == 'on'     # RGB-only: on
        first = Matched(int(sequence.stamps_ns[0]), {'labels': (sequence.render_frame(0).labels_hw, None),
                                                     'pose': sequence.poses_n44[0]})
        node._fuse_scan(first)                      # before any camera_info: it waits, not dropped
        assert done == [] and len(node._waiting_for_info) == 1
        node.inputs.intrinsics = sequence.intrinsics
        node._scan_waiting()
        assert done == ['skipped'] and not node._waiting_for_info
        for index in range(2, 60, 2):
            node._fuse_scan(Matched(int(sequence.stamps_ns[index]), {
                'labels': (sequence.render_frame(index).labels_hw, None), 'pose': sequence.poses_n44[index]}))
            if index == 20:
                assert set(done) == {'skipped'} and len(node.fusion.scan_map.wall_points()) == 0
                assert 'unknown' in node.diagnostic_values['floor_z_source']
                result = node.set_parameters([Parameter('floor_z_m', value=0.0)])[0]
                assert result.successful
        assert done[-1] == 'fused' and node.fusion.scan_map.floor_z_m == 0.0
        assert node.diagnostic_values['floor_z_source'] == 'parameter floor_z_m'
        assert len(node.fusion.scan_map.wall_points()) > 300           # the early frames were re-fused too
        assert not node.set_parameters([Parameter('voxel_size_m', value=0.1)])[0].successful    # read-only
    finally:
        node.destroy_node()


def test_an_rgb_only_camera_publishes_the_visible_floor_scan_walls_instead_of_stereo_ones(context):
    # Stereo depth of the walls of one frame, then floor scans of a spin: the published walls are
    # the floor scan's alone (its visible cells), both with floor_scan_with_stereo_walls.
    from perimeter_nodes.core.sync import Matched
    from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    sequence = generate(SynthConfig(seed=8, kind='rectangle', n_frames=40, path_kind='spin', width=160, height=120,
                                    noise=False))
    nodes = {both: TsdfFuserNode(context=context, parameter_overrides=[
        Parameter('floor_z_m', value=0.0), Parameter('floor_scan_with_stereo_walls', value=both),
        Parameter('wall_completion', value='off')]) for both in (False, True)}
    try:
        for both, node in nodes.items():
            node.frame_done = lambda stamp, status: None
            node.inputs.intrinsics = sequence.intrinsics
            view = sequence.render_frame(0)
            node._fuse(Matched(int(sequence.stamps_ns[0]), {'depth': view.depth_hw, 'labels': view.labels_hw,
                                                            'pose': sequence.poses_n44[0]}))
            stereo = node.map.wall_points()
            assert len(node.fusion.wall_points()) == len(stereo) > 0       # no floor scan yet: the TSDF's
            assert not node.fusion.wall_cloud()[1]
            for index in range(0, 40, 2):
                node._fuse_scan(Matched(int(sequence.stamps_ns[index]), {
                    'labels': (sequence.render_frame(index).labels_hw, None), 'pose': sequence.poses_n44[index]}))
            floor = node.fusion.scan_map.visible_wall_points(node.fusion.viewpoints()[:, :2])
            assert len(floor) > 300
            node.map.store.replaced = 5
            node._update_diagnostics()
            node._update_diagnostics()
            assert node.counters['keyframes_replaced'] == 5         # the stage's totals, not summed per call
            assert len(node.fusion.wall_points()) == len(floor) + (len(stereo) if both else 0)
            published = []
            node.pub.publish = published.append
            node.publish_wall_points()
            # the floor scan's visible cells alone are marked so: the estimator does not cull them
            assert messages.cloud_all_visible(messages.deserialize(published[0], messages.POINT_CLOUD2)) == (not both)
    finally:
        for node in nodes.values():
            node.destroy_node()


def test_depth_at_the_fusion_width_is_fused_with_labels_of_the_full_colour_image(context):
    # mvs_depth sends depth at fusion_width_px; the network labels the colour image at its own size
    import cv2

    from perimeter_nodes.core.sync import Matched
    from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    sequence = generate(SynthConfig(seed=7, kind='rectangle', n_frames=4, width=160, height=120, noise=False))
    node = TsdfFuserNode(context=context)
    done = []
    node.frame_done = lambda stamp, status: done.append(status)
    try:
        node.inputs.intrinsics = sequence.intrinsics
        view = sequence.render_frame(0)
        half_hw = cv2.resize(view.depth_hw, (80, 60), interpolation=cv2.INTER_NEAREST)
        node._fuse(Matched(int(sequence.stamps_ns[0]), {'depth': half_hw, 'labels': view.labels_hw,
                                                        'pose': sequence.poses_n44[0]}))
        assert done == ['fused'] and len(node.map.wall_points()) > 0
        node.handle_frames([Matched(int(sequence.stamps_ns[1]), {'depth': half_hw, 'labels': view.labels_hw[:, :100],
                                                                 'pose': sequence.poses_n44[1]})], [], node._fuse)
        assert done[-1] == 'dropped' and node.counters['labels_size_mismatch'] == 1    # another camera's
    finally:
        node.destroy_node()
