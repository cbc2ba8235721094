"""wall_seg: labels each depth frame 0 other, 1 floor, 2 wall, 3 ceiling on /perimeter/labels
(mono8, the depth's header), from depth normals and the gravity the pose gives."""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import Image

from ..core.io import messages
from ..core.segmentation.geometric import GeometricSegConfig, GeometricSegmenter
from ..core.sync import StampMatcher
from .base import GraphNode, run
from .inputs import CameraInputs
from .qos import stream_qos


class WallSegNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('wall_seg', **kwargs)
        d = GeometricSegConfig()
        cfg = GeometricSegConfig(
            vertical_max_abs_nz=self.param('vertical_max_abs_nz', d.vertical_max_abs_nz,
                                           '|n_z| below which a surface is vertical (wall)', (0.0, 1.0)),
            horizontal_min_abs_nz=self.param('horizontal_min_abs_nz', d.horizontal_min_abs_nz,
                                             '|n_z| above which a surface is horizontal', (0.0, 1.0)),
            wall_min_height_m=self.param('wall_min_height_m', d.wall_min_height_m,
                                         'walls start this far above the floor (m)', (0.0, 2.0)))
        self.segmenter = GeometricSegmenter(cfg)
        tol_ms = self.param('stamp_tolerance_ms', 20.0, 'largest stamp difference matched (ms)', (0.0, 1000.0))
        self.matcher = StampMatcher(('depth', 'pose'), int(tol_ms * 1e6))
        self.pub = self.create_publisher(Image, self.param('output_topic', '/perimeter/labels', 'labels output'),
                                         stream_qos())
        self.inputs = CameraInputs(self, on_pose=self._on_pose, on_depth=self._on_depth,
                                   depth_topic_param='input_depth_topic', depth_topic_default='/perimeter/depth',
                                   depth_is_sensor=False)

    def _on_pose(self, stamp_ns: int, world_T_cam: np.ndarray) -> None:
        self._handle(*self.matcher.add('pose', stamp_ns, world_T_cam))

    def _on_depth(self, stamp_ns: int, depth_hw: np.ndarray) -> None:
        self._handle(*self.matcher.add('depth', stamp_ns, depth_hw))

    def _handle(self, matched: list, dropped: list) -> None:
        self.handle_frames(matched, dropped, self._label)

    def _label(self, m) -> None:
        depth_hw = m.items['depth']
        intr = self.inputs.intrinsics_for(depth_hw.shape, 'depth')
        with self.timed('segmentation'):
            labels = self.segmenter.segment(depth_hw, intr.K_33, m.items['pose'])
            raw = messages.serialize(messages.labels_to_image(labels, m.stamp_ns, self.inputs.camera_frame))
        self.pub.publish(raw)
        self.counters['frames_out'] += 1


def main(args=None) -> int:
    return run(WallSegNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
