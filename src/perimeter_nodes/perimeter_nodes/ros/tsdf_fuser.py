"""tsdf_fuser: fuses the wall pixels of /perimeter/depth (where /perimeter/labels says wall) into
a TSDF and publishes the fused wall surface on /perimeter/wall_points (PointCloud2 in map) at a
set rate, or at once when `~/flush` is called; with each cloud, the camera centres of the stored
keyframes on /perimeter/viewpoints (PointCloud2 in map, the same stamp), which tell the estimator
where the room is free.

The fused frames are kept in a bounded keyframe store (core/fusion/map_store.py), so the map can be
saved (`~/save`, autosave), loaded (`~/load`, `load_on_start`) and rebuilt: on a correction of the
map frame (a relocalisation or loop closure: the pose jumps while the view stays, checked against
the depth and the map, core/fusion/relocalisation.py) the keyframes stored before it are moved by
the correction and re-fused. Fast camera motion never moves the map. `~/reset` starts over and publishes an empty cloud, which the estimator
takes as "no perimeter".

While the camera publishes no depth of its own (`camera_depth_topic` has no publisher: the depth
is multi-view stereo, which leaves plain walls empty and gives nothing while the camera only
turns), two things use where the walls meet the floor and the ceiling:
- `floor_scan: auto` (default): every labelled frame with a pose is a virtual laser scan on the
  floor plane (core/fusion/floor_scan.py), fused in a 2D wall-evidence grid; its wall cells that
  a viewpoint sees unhidden by nearer ones are published instead of the TSDF's stereo walls
  (`floor_scan_with_stereo_walls`: both), in a cloud whose `visible` field tells the estimator
  that no culling is needed. It needs the floor height: `floor_z_m` when given
  (finite), else the one measured from the stereo depth of floor pixels (`/diagnostics` says
  which, and how sure); frames scanned before it is known are kept and fused then. Every such
  frame ends as `fused` (or `skipped` while the floor is unknown), whether or not it had depth.
- `wall_completion: auto` (default) fills wall pixels of the stereo depth from the contacts
  (core/fusion/completion.py) before TSDF fusion.
`on` uses them always, `off` never. Sensor depth is fused as it comes."""
from __future__ import annotations

from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ..core.errors import InputError
from ..core.fusion.floor_scan import FloorScanConfig
from ..core.fusion.map_store import KeyframeStoreConfig
from ..core.fusion.relocalisation import PoseJumpConfig
from ..core.fusion.tsdf import TsdfConfig
from ..core.fusion.wall_fusion import FusionConfig, WallFusion
from ..core.io import messages
from ..core.sync import StampMatcher
from .base import STEREO_WANTED_TOPIC, FrameRejected, FrameStatus, GraphNode, run
from .inputs import CameraInputs, sensor_depth_published
from .qos import latched_qos, stream_qos
from .state_services import StateServices

STATE_FILE = 'tsdf_fuser.npz'
MAX_WAITING_FOR_INFO = 30


class TsdfFuserNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('tsdf_fuser', **kwargs)
        self.fusion_config = replace(
            self.declare_config(FusionConfig, on_change={'floor_z_m': self._set_floor_z}),
            tsdf=self.declare_config(TsdfConfig), store=self.declare_config(KeyframeStoreConfig),
            jumps=self.declare_config(PoseJumpConfig), scan=self.declare_config(FloorScanConfig))
        self.camera_depth_topic = self.param('camera_depth_topic', '/camera/depth/image_raw',
                                             "auto: the camera's own depth topic (no publisher: RGB-only)")
        self.tolerance_ns = int(1e6 * self.param('stamp_tolerance_ms', 20.0, 'largest stamp difference matched (ms)',
                                                 (0.0, 1000.0)))
        self.world_frame = self.param('world_frame', 'map', 'frame of the published wall points')
        self.topics = {
            'output': self.param('output_topic', '/perimeter/wall_points', 'wall point cloud output'),
            'viewpoints': self.param('viewpoints_topic', '/perimeter/viewpoints',
                                     'camera centres of the fused keyframes, published with each wall cloud'),
            'labels': self.param('labels_topic', '/perimeter/labels', 'labels input'),
            'stereo_wanted': self.param('stereo_wanted_topic', STEREO_WANTED_TOPIC,
                                        'whether the fusion has use for stereo depth now (latched Bool, read by '
                                        'mvs_depth)')}
        self.publish_period_s = self.param('publish_period_s', 1.0, 'period of wall-point publication (s)',
                                           (0.05, 60.0))
        self.inputs = CameraInputs(self, on_pose=self._on_pose, on_depth=self._on_depth,
                                   depth_topic_param='input_depth_topic', depth_topic_default='/perimeter/depth',
                                   depth_is_sensor=False, on_info=self._scan_waiting)
        self.state_services = StateServices(self, STATE_FILE, save=self._save, load=self._load, reset=self._reset,
                                            revision=lambda: self.fusion.revision)
        self.fusion: WallFusion | None = None       # made by configure_resources

    def configure_resources(self) -> None:
        """A fresh map (continued from the saved one with `load_on_start`), the stamp matchers, the
        publishers, subscriptions, publication timer and services."""
        # floor_z_m as it stands now (runtime changes)
        self.fusion = WallFusion(self.read_config(FusionConfig, self.fusion_config), background=True)
        self.map = self.fusion.map
        self.matcher = StampMatcher(('depth', 'labels', 'pose'), self.tolerance_ns)
        self.scan_matcher = StampMatcher(('labels', 'pose'), self.tolerance_ns)
        # labelled frames that came before any camera_info (it arrives from another publisher)
        self._waiting_for_info: deque = deque()
        self.pub = self.create_publisher(PointCloud2, self.topics['output'], latched_qos())
        self.viewpoints_pub = self.create_publisher(PointCloud2, self.topics['viewpoints'], latched_qos())
        self.stereo_wanted_pub = self.create_publisher(Bool, self.topics['stereo_wanted'], latched_qos())
        self._stereo_wanted: bool | None = None
        self.subscribe(Image, self.topics['labels'], self._on_labels_raw, stream_qos())
        self.inputs.subscribe()
        self.create_timer(self.publish_period_s, self._publish_if_new)
        self.create_service(Trigger, '~/flush', self._on_flush)
        self._published_revision = self.fusion.revision
        self.state_services.start()
        self._update_diagnostics()

    def release_resources(self) -> None:
        self.fusion = self.map = self.matcher = self.scan_matcher = None

    # ---------------------------------------------------------------- fusion
    def _on_labels_raw(self, raw: bytes) -> None:
        try:
            msg = messages.deserialize(raw, messages.IMAGE)
            labels, layout_floor = messages.image_to_labels_and_layout(msg)
        except InputError as err:
            self.warn('bad_labels', f'skipping labels: {err}')
            return
        stamp_ns = messages.stamp_to_ns(msg.header.stamp)
        if self._matches_scans():       # a scan's labels: (codes, the empty room's floor or None)
            self.handle_frames(*self.scan_matcher.add('labels', stamp_ns, (labels, layout_floor)), self._fuse_scan)
        self._handle(*self.matcher.add('labels', stamp_ns, labels))

    def _on_pose(self, stamp_ns: int, world_T_cam: np.ndarray) -> None:
        if self._matches_scans():
            self.handle_frames(*self.scan_matcher.add('pose', stamp_ns, world_T_cam), self._fuse_scan)
        self._handle(*self.matcher.add('pose', stamp_ns, world_T_cam))

    def _on_depth(self, stamp_ns: int, depth_hw: np.ndarray) -> None:
        self._handle(*self.matcher.add('depth', stamp_ns, depth_hw))

    def _handle(self, matched: list, dropped: list) -> None:
        if self._matches_scans():
            # every labelled frame ends in _fuse_scan; labels without (stereo) depth are no loss
            self.counters['labels_without_depth'] += len(dropped)
            dropped = []
        self.handle_frames(matched, dropped, self._fuse)

    def _matches_scans(self) -> bool:
        """Whether labelled frames are matched with their pose alone (and end there): while the
        camera is RGB-only (its stereo depth comes for keyframes only), or with `floor_scan: on`."""
        self._camera_depth()
        return self.fusion.config.floor_scan == 'on' or not self.fusion.camera_depth

    def _camera_depth(self) -> None:
        """Tell the fusion stage whether the camera publishes depth of its own (it decides 'auto')."""
        self.fusion.camera_depth = sensor_depth_published(self, self.camera_depth_topic)

    def _set_floor_z(self, value: float) -> None:
        if getattr(self, 'fusion', None) is not None:   # (also called as the parameter is declared)
            self.fusion.floor_z_m = float(value)       # read by the next frame (fuse_scan): no fusion here

    def _scan_waiting(self) -> None:
        """Scan the labelled frames that waited for the first camera_info."""
        while self._waiting_for_info:
            self.handle_frames([self._waiting_for_info.popleft()], [], self._fuse_scan)

    def _fuse_scan(self, m) -> None:
        self._camera_depth()
        if not self.fusion.scans:
            self.frame_done(m.stamp_ns, FrameStatus.SKIPPED)
            return
        (labels_hw, layout_floor_hw), world_T_cam = m.items['labels'], m.items['pose']
        if self.inputs.intrinsics is None:      # wait for it (bounded): the labels often come first
            self._waiting_for_info.append(m)
            if len(self._waiting_for_info) > MAX_WAITING_FOR_INFO:
                old = self._waiting_for_info.popleft()
                self.drop(old.stamp_ns, 'no_camera_info', f'frame at {old.stamp_ns} ns dropped: no valid camera_info '
                                                          f'received while {MAX_WAITING_FOR_INFO} more frames came')
            return
        intr = self.inputs.intrinsics_for(labels_hw.shape, 'labels', resampled=True)
        with self.timed('floor_scan'):
            floor_known = self.fusion.fuse_scan(m.stamp_ns, labels_hw, intr.K_33, world_T_cam, layout_floor_hw)
        self.counters['frames_scanned'] += 1
        self._update_diagnostics()
        self.frame_done(m.stamp_ns, FrameStatus.FUSED if floor_known else FrameStatus.SKIPPED)

    def _fuse(self, m) -> None:
        self._camera_depth()
        depth_hw, labels_hw = m.items['depth'], m.items['labels']
        intr = self.inputs.intrinsics_for(depth_hw.shape, 'depth', resampled=True)
        if labels_hw.shape != depth_hw.shape:
            self.inputs.intrinsics_for(labels_hw.shape, 'labels', resampled=True)    # the same camera
        try:
            with self.timed('fusion'):
                result = self.fusion.fuse_depth(m.stamp_ns, depth_hw, labels_hw, intr, m.items['pose'])
        except InputError as err:
            raise FrameRejected('fusion_rejected', str(err)) from err
        if result.new_T_old is not None:
            t, yaw = result.new_T_old[:3, 3], np.degrees(np.arctan2(result.new_T_old[1, 0], result.new_T_old[0, 0]))
            self.warn('pose_jumps', f'map frame correction verified at {m.stamp_ns} ns: {np.linalg.norm(t):.2f} m, '
                                    f'{yaw:.1f} deg yaw; rebuilt the TSDF from {len(self.map.store)} keyframes')
        self.counters['frames_fused'] += 1
        self._update_diagnostics()
        self.frame_done(m.stamp_ns, FrameStatus.FUSED)

    def _say_stereo_wanted(self, again: bool = False) -> None:
        """Publish whether the fusion has use for stereo depth (camera depth as the last frame found
        it): when that changes, and `again` (each publication period, for an mvs_depth that was not
        active when the latched one came)."""
        wanted = self.fusion.needs_stereo
        if wanted != self._stereo_wanted or again:
            self._stereo_wanted = wanted
            self.stereo_wanted_pub.publish(messages.serialize(messages.bool_message(wanted)))
            self.diagnostic_values['stereo_wanted'] = str(wanted).lower()

    def _update_diagnostics(self) -> None:
        self._say_stereo_wanted()
        values, counters = self.fusion.diagnostics()
        self.diagnostic_values.update(values)
        for name, count in counters.items():   # totals of the stage: set, not added (Counter.update adds)
            self.counters[name] = count

    # ---------------------------------------------------------------- output
    def _publish_if_new(self) -> None:
        """Publish when the map moved, not while a rebuild runs (after a load the live TSDF is
        still empty; after a correction it is still in the old frame): its swap moves the map."""
        try:
            self.map.poll()
        except InputError as err:
            self.warn('rebuild_failed', str(err))
        self.diagnostic_values['rebuilding'] = str(self.map.rebuilding).lower()
        if self.is_active:
            self._say_stereo_wanted(again=True)
        if self.fusion.revision != self._published_revision and not self.map.rebuilding and self.is_active:
            self.publish_wall_points()

    def publish_wall_points(self) -> int:
        self._camera_depth()
        with self.timed('extraction'):
            viewpoints_n3 = self.fusion.viewpoints()
            points, visible = self.fusion.wall_cloud(viewpoints_n3)
            stamp_ns = self.fusion.latest_stamp_ns
            raw = messages.serialize(messages.points_to_cloud(points, stamp_ns, self.world_frame, visible))
            viewpoints_raw = messages.serialize(messages.points_to_cloud(viewpoints_n3, stamp_ns, self.world_frame))
        self.viewpoints_pub.publish(viewpoints_raw)     # first: the estimator takes the latest with the cloud
        self.pub.publish(raw)
        self._published_revision = self.fusion.revision
        return len(points)

    def _on_flush(self, request, response):
        self.map.poll()
        response.success = True
        if self.map.rebuilding:
            response.message = 'the TSDF is being rebuilt: its wall points are published when it is done'
            return response
        n = self.publish_wall_points()
        response.message = f'published {n} wall points from {self.map.frames_integrated} fused frames'
        return response

    # ---------------------------------------------------------------- state
    def _save(self, path: Path) -> str:
        with self.timed('save'):
            self.fusion.save(path)
        return f'saved {len(self.map.store)} keyframes and {len(self.fusion.scan_map.scans)} floor scans to {path}'

    def _load(self, path: Path) -> str:
        with self.timed('load'):
            n, note = self.fusion.load(path)    # the TSDF is rebuilt in the background; its swap publishes it
        if note:
            self.get_logger().error(f'{path}: {note}')
        self._update_diagnostics()
        return (f'loaded {n} keyframes and {len(self.fusion.scan_map.scans)} floor scans from {path} '
                f'({len(self.map.store)} keyframes kept, max_keyframes); the TSDF is being rebuilt in the background '
                f'and published when done{"; " + note if note else ""}')

    def _reset(self) -> str:
        self.fusion.reset()
        self._update_diagnostics()
        self.publish_wall_points()  # an empty cloud: the estimator clears its perimeter
        return 'map reset: empty TSDF and keyframe store; published an empty wall cloud'


def main(args=None) -> int:
    return run(TsdfFuserNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
