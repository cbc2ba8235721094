"""mvs_depth: publishes /perimeter/depth (32FC1 metres, the colour image's header) per frame.

Sensor depth, when the camera has it, passes through (16UC1 millimetres become metres, invalid
values 0, resized to the colour resolution). For RGB-only input, depth comes from multi-view
stereo over nearby posed frames; until that estimator is available the node says so and
publishes nothing (it never invents depth).
"""
from __future__ import annotations

import cv2
import numpy as np
from sensor_msgs.msg import Image

from ..core.io import messages
from ..core.sync import StampMatcher
from .base import GraphNode, run
from .inputs import CameraInputs
from .qos import stream_qos


class MvsDepthNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('mvs_depth', **kwargs)
        self.mode = self.param('depth_source', 'auto', 'auto: sensor depth when the depth topic publishes, '
                               'else multi-view stereo; sensor; mvs', choices=('auto', 'sensor', 'mvs'))
        tol_ms = self.param('stamp_tolerance_ms', 20.0, 'largest stamp difference matched (ms)', (0.0, 1000.0))
        self.pub = self.create_publisher(Image, self.param('output_topic', '/perimeter/depth', 'depth output'),
                                         stream_qos())
        self.rgbd = StampMatcher(('image', 'depth'), int(tol_ms * 1e6))
        self.mvs = StampMatcher(('image', 'pose'), int(tol_ms * 1e6))
        self.depth_grace_ns = int(1e9 * self.param(
            'depth_grace_s', 1.0, 'auto mode: stream time to wait for a first depth image before using MVS (s)',
            (0.0, 30.0)))
        self.sensor_depth_seen = False
        self._first_image_ns: int | None = None
        self.inputs = CameraInputs(self, on_image=self._on_image, on_pose=self._on_pose,
                                   on_depth=None if self.mode == 'mvs' else self._on_depth)

    def _on_depth(self, stamp_ns: int, depth_hw: np.ndarray) -> None:
        self.sensor_depth_seen = True
        self._handle(*self.rgbd.add('depth', stamp_ns, depth_hw), passthrough=True)

    def _on_pose(self, stamp_ns: int, world_T_cam: np.ndarray) -> None:
        if self._uses_mvs():
            self._handle(*self.mvs.add('pose', stamp_ns, world_T_cam), passthrough=False)

    def _on_image(self, stamp_ns: int, rgb_hw3: np.ndarray) -> None:
        if self._first_image_ns is None:
            self._first_image_ns = stamp_ns
        in_grace = self.mode == 'auto' and stamp_ns - self._first_image_ns < self.depth_grace_ns
        if self._uses_mvs() and not in_grace:
            if self.rgbd.pending():
                self._handle([], self.rgbd.drain('no depth image arrived for it'), passthrough=True)
            self._handle(*self.mvs.add('image', stamp_ns, rgb_hw3), passthrough=False)
        else:
            self._handle(*self.rgbd.add('image', stamp_ns, rgb_hw3), passthrough=True)

    def _uses_mvs(self) -> bool:
        """auto: MVS until a sensor depth image has been seen (after the grace period)."""
        return self.mode == 'mvs' or (self.mode == 'auto' and not self.sensor_depth_seen)

    def _handle(self, matched: list, dropped: list, passthrough: bool) -> None:
        for d in dropped:
            self.warn('frame_unmatched', f'frame at {d.stamp_ns} ns dropped: {d.reason}')
            self.frame_done(d.stamp_ns, 'dropped')
        for m in matched:
            if passthrough:
                self._publish_sensor_depth(m.stamp_ns, m.items['image'], m.items['depth'])
            else:
                self.warn('rgb_only_unsupported', 'RGB-only input: multi-view-stereo depth is not available '
                          'in this build; publish a depth topic or wait for the MVS release')
                self.frame_done(m.stamp_ns, 'dropped')

    def _publish_sensor_depth(self, stamp_ns: int, rgb_hw3: np.ndarray, depth_hw: np.ndarray) -> None:
        with self.timed('depth'):
            h, w = rgb_hw3.shape[:2]
            if depth_hw.shape != (h, w):
                self.warn('depth_resized', f'depth {depth_hw.shape[1]}x{depth_hw.shape[0]} resized to the '
                                           f'colour image {w}x{h}')
                depth_hw = cv2.resize(depth_hw, (w, h), interpolation=cv2.INTER_NEAREST)
            raw = messages.serialize(messages.depth_to_image(depth_hw, stamp_ns, self.inputs.camera_frame))
        self.pub.publish(raw)
        self.counters['frames_out'] += 1


def main(args=None) -> int:
    return run(MvsDepthNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
