"""tsdf_fuser's wall completion: on for an RGB-only camera (auto), never with `off`, and it fills walls."""
import time

import numpy as np
from rclpy.parameter import Parameter


def test_auto_completion_runs_only_while_the_camera_publishes_no_depth(context):
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from perimeter_nodes.ros.tsdf_fuser import TsdfFuserNode
    node = TsdfFuserNode(context=context)
    off = TsdfFuserNode(context=context, parameter_overrides=[Parameter('wall_completion', value='off')])
    camera = Node('rgbd_camera', context=context)
    try:
        assert node._completes() and not off._completes()        # nobody publishes camera depth: RGB-only
        assert node.diagnostic_values['wall_completion'] == 'on'
        camera.create_publisher(Image, '/camera/depth/image_raw', 1)
        deadline = time.monotonic() + 10.0
        while node._completes() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not node._completes()                              # an RGB-D camera: its depth is fused as is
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
            node.inputs.intrinsics_for = lambda shape, source: sequence.intrinsics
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
