"""tsdf_fuser: fuses the wall pixels of /perimeter/depth (where /perimeter/labels says wall) into
a TSDF and publishes the fused wall surface on /perimeter/wall_points (PointCloud2 in map) at a
set rate, or at once when `~/flush` is called."""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import Image, PointCloud2
from std_srvs.srv import Trigger

from ..core.errors import InputError
from ..core.fusion.tsdf import TsdfConfig, TsdfFuser
from ..core.io import messages
from ..core.sync import StampMatcher
from .base import FrameRejected, GraphNode, run
from .inputs import CameraInputs
from .qos import latched_qos, stream_qos


class TsdfFuserNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('tsdf_fuser', **kwargs)
        d = TsdfConfig()
        self.fuser = TsdfFuser(TsdfConfig(
            voxel_size_m=self.param('voxel_size_m', d.voxel_size_m, 'TSDF voxel edge (m)', (0.005, 0.5)),
            truncation_m=self.param('truncation_m', d.truncation_m, 'SDF truncation distance (m)', (0.01, 2.0)),
            max_depth_m=self.param('max_depth_m', d.max_depth_m, 'depth beyond this is not fused (m)', (0.5, 50.0)),
            min_depth_m=self.param('min_depth_m', d.min_depth_m, 'depth below this is not fused (m)', (0.0, 5.0))))
        self.wall_label = messages.LABEL_WALL
        tol_ms = self.param('stamp_tolerance_ms', 20.0, 'largest stamp difference matched (ms)', (0.0, 1000.0))
        self.matcher = StampMatcher(('depth', 'labels', 'pose'), int(tol_ms * 1e6))
        self.world_frame = self.param('world_frame', 'map', 'frame of the published wall points')
        self.pub = self.create_publisher(PointCloud2, self.param('output_topic', '/perimeter/wall_points',
                                                                 'wall point cloud output'), latched_qos())
        self.subscribe(Image, self.param('labels_topic', '/perimeter/labels', 'labels input'),
                       self._on_labels_raw, stream_qos())
        self.inputs = CameraInputs(self, on_pose=self._on_pose, on_depth=self._on_depth,
                                   depth_topic_param='input_depth_topic', depth_topic_default='/perimeter/depth',
                                   depth_is_sensor=False)
        period = self.param('publish_period_s', 1.0, 'period of wall-point publication (s)', (0.05, 60.0))
        self.create_timer(period, self._publish_if_new)
        self.create_service(Trigger, '~/flush', self._on_flush)
        self._latest_stamp_ns = 0
        self._published_frames = 0

    def _on_labels_raw(self, raw: bytes) -> None:
        try:
            msg = messages.deserialize(raw, messages.IMAGE)
            labels = messages.image_to_labels(msg)
        except InputError as err:
            self.warn('bad_labels', f'skipping labels: {err}')
            return
        self._handle(*self.matcher.add('labels', messages.stamp_to_ns(msg.header.stamp), labels))

    def _on_pose(self, stamp_ns: int, world_T_cam: np.ndarray) -> None:
        self._handle(*self.matcher.add('pose', stamp_ns, world_T_cam))

    def _on_depth(self, stamp_ns: int, depth_hw: np.ndarray) -> None:
        self._handle(*self.matcher.add('depth', stamp_ns, depth_hw))

    def _handle(self, matched: list, dropped: list) -> None:
        self.handle_frames(matched, dropped, self._fuse)

    def _fuse(self, m) -> None:
        depth_hw, labels_hw = m.items['depth'], m.items['labels']
        intr = self.inputs.intrinsics_for(depth_hw.shape, 'depth')
        if labels_hw.shape != depth_hw.shape:
            raise FrameRejected('labels_size_mismatch', 'labels and depth differ in size')
        try:
            with self.timed('fusion'):
                self.fuser.integrate(depth_hw, intr, m.items['pose'], labels_hw == self.wall_label)
        except InputError as err:
            raise FrameRejected('fusion_rejected', str(err)) from err
        self._latest_stamp_ns = max(self._latest_stamp_ns, m.stamp_ns)
        self.counters['frames_fused'] += 1
        self.frame_done(m.stamp_ns, 'fused')

    def _publish_if_new(self) -> None:
        if self.fuser.frames_integrated > self._published_frames:
            self.publish_wall_points()

    def publish_wall_points(self) -> int:
        with self.timed('extraction'):
            points = self.fuser.wall_points()
            raw = messages.serialize(messages.points_to_cloud(points, self._latest_stamp_ns, self.world_frame))
        self.pub.publish(raw)
        self._published_frames = self.fuser.frames_integrated
        return len(points)

    def _on_flush(self, request, response):
        n = self.publish_wall_points()
        response.success = True
        response.message = f'published {n} wall points from {self.fuser.frames_integrated} fused frames'
        return response


def main(args=None) -> int:
    return run(TsdfFuserNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
