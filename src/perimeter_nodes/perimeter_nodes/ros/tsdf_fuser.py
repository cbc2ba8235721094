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

`wall_completion: auto` (default) fills wall pixels from where the walls meet the floor and the
ceiling (core/fusion/completion.py) while the camera publishes no depth of its own
(`camera_depth_topic` has no publisher: the depth is multi-view stereo, which leaves plain walls
empty); `on` always, `off` never. Sensor depth is fused as it comes."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from sensor_msgs.msg import Image, PointCloud2
from std_srvs.srv import Trigger

from ..core.errors import InputError
from ..core.fusion.completion import WallCompleter
from ..core.fusion.map_store import KeyframeStoreConfig, WallMap
from ..core.fusion.relocalisation import PoseJumpConfig
from ..core.fusion.tsdf import TsdfConfig
from ..core.io import messages
from ..core.sync import StampMatcher
from .base import FrameRejected, GraphNode, run
from .inputs import CameraInputs
from .qos import latched_qos, stream_qos
from .state_services import StateServices

STATE_FILE = 'tsdf_fuser.npz'


class TsdfFuserNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('tsdf_fuser', **kwargs)
        d, s, j = TsdfConfig(), KeyframeStoreConfig(), PoseJumpConfig()
        self.map = WallMap(
            TsdfConfig(
                voxel_size_m=self.param('voxel_size_m', d.voxel_size_m, 'TSDF voxel edge (m)', (0.005, 0.5)),
                truncation_m=self.param('truncation_m', d.truncation_m, 'SDF truncation distance (m)', (0.01, 2.0)),
                max_depth_m=self.param('max_depth_m', d.max_depth_m, 'depth beyond this is not fused (m)',
                                       (0.5, 50.0)),
                min_depth_m=self.param('min_depth_m', d.min_depth_m, 'depth below this is not fused (m)',
                                       (0.0, 5.0))),
            KeyframeStoreConfig(
                max_keyframes=self.param('max_keyframes', s.max_keyframes, 'keyframes kept for rebuilds and '
                                         'saves (oldest dropped beyond)', (1, 100000)),
                replace_translation_m=self.param('keyframe_replace_translation_m', s.replace_translation_m,
                                                 'a keyframe this close to a stored one replaces it (m)', (0.0, 5.0)),
                replace_rotation_deg=self.param('keyframe_replace_rotation_deg', s.replace_rotation_deg,
                                                '... and turned at most this much (deg)', (0.0, 180.0))),
            PoseJumpConfig(
                translation_m=self.param('pose_jump_translation_m', j.translation_m,
                                         'a pose moving more than this between two frames is checked for a map '
                                         'correction (m)', (0.01, 100.0)),
                rotation_deg=self.param('pose_jump_rotation_deg', j.rotation_deg,
                                        '... or turning more than this (deg)', (0.1, 180.0)),
                window_s=self.param('pose_jump_window_s', j.window_s,
                                    '... within this much stream time (s)', (0.001, 10.0)),
                speed_factor=self.param('pose_jump_speed_factor', j.speed_factor,
                                        'the thresholds grow to this times the motion the recent camera speed '
                                        'predicts over the gap', (0.0, 100.0)),
                verify_window_s=self.param('pose_jump_verify_window_s', j.verify_window_s,
                                           'a suspected correction the map cannot confirm within this much stream '
                                           'time is dropped (s)', (0.0, 60.0)),
                enabled=self.param('pose_jump_rebuild', j.enabled,
                                   'apply verified map-frame corrections (move the keyframes, rebuild the TSDF)')),
            background=True)
        self.wall_label = messages.LABEL_WALL
        self.completion = self.param('wall_completion', 'auto', 'fill wall pixels from the floor and ceiling '
                                     'contacts: auto (while the camera publishes no depth), on, off',
                                     choices=('auto', 'on', 'off'))
        self.camera_depth_topic = self.param('camera_depth_topic', '/camera/depth/image_raw',
                                             "auto: the camera's own depth topic (no publisher: RGB-only)")
        self.completer = WallCompleter()
        tol_ms = self.param('stamp_tolerance_ms', 20.0, 'largest stamp difference matched (ms)', (0.0, 1000.0))
        self.matcher = StampMatcher(('depth', 'labels', 'pose'), int(tol_ms * 1e6))
        self.world_frame = self.param('world_frame', 'map', 'frame of the published wall points')
        self.pub = self.create_publisher(PointCloud2, self.param('output_topic', '/perimeter/wall_points',
                                                                 'wall point cloud output'), latched_qos())
        self.viewpoints_pub = self.create_publisher(
            PointCloud2, self.param('viewpoints_topic', '/perimeter/viewpoints',
                                    'camera centres of the fused keyframes, published with each wall cloud'),
            latched_qos())
        self.subscribe(Image, self.param('labels_topic', '/perimeter/labels', 'labels input'),
                       self._on_labels_raw, stream_qos())
        self.inputs = CameraInputs(self, on_pose=self._on_pose, on_depth=self._on_depth,
                                   depth_topic_param='input_depth_topic', depth_topic_default='/perimeter/depth',
                                   depth_is_sensor=False)
        period = self.param('publish_period_s', 1.0, 'period of wall-point publication (s)', (0.05, 60.0))
        self.create_timer(period, self._publish_if_new)
        self.create_service(Trigger, '~/flush', self._on_flush)
        self._latest_stamp_ns = 0
        self._published_revision = self.map.revision
        self.state_services = StateServices(self, STATE_FILE, save=self._save, load=self._load, reset=self._reset,
                                   revision=lambda: self.map.revision)
        self._update_diagnostics()

    def configure_resources(self) -> None:
        if len(self.map.store) == 0:  # a (re)started node: continue from the saved map if asked to
            self.state_services.start()

    # ---------------------------------------------------------------- fusion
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
            if self._completes():
                with self.timed('completion'):
                    depth_hw = self.completer.complete(depth_hw, labels_hw, intr.K_33, m.items['pose'])
            with self.timed('fusion'):
                result = self.map.integrate(m.stamp_ns, depth_hw, intr, m.items['pose'], labels_hw == self.wall_label)
        except InputError as err:
            raise FrameRejected('fusion_rejected', str(err)) from err
        if result.new_T_old is not None:
            t, yaw = result.new_T_old[:3, 3], np.degrees(np.arctan2(result.new_T_old[1, 0], result.new_T_old[0, 0]))
            self.warn('pose_jumps', f'map frame correction verified at {m.stamp_ns} ns: {np.linalg.norm(t):.2f} m, '
                                    f'{yaw:.1f} deg yaw; rebuilt the TSDF from {len(self.map.store)} keyframes')
        self._latest_stamp_ns = max(self._latest_stamp_ns, m.stamp_ns)
        self.counters['frames_fused'] += 1
        self._update_diagnostics()
        self.frame_done(m.stamp_ns, 'fused')

    def _completes(self) -> bool:
        completes = self.completion == 'on' or (self.completion == 'auto'
                                                and self.count_publishers(self.camera_depth_topic) == 0)
        self.diagnostic_values['wall_completion'] = 'on' if completes else 'off'
        return completes

    def _update_diagnostics(self) -> None:
        store = self.map.store
        floor_z, ceiling_z = self.completer.floor_z_m, self.completer.ceiling_z_m
        self.diagnostic_values['floor_z_m'] = 'unknown' if floor_z is None else f'{floor_z:.2f}'
        self.diagnostic_values['ceiling_z_m'] = 'unknown' if ceiling_z is None else f'{ceiling_z:.2f}'
        for name, count in self.map.jumps.counts.items():
            self.counters[f'jumps_{name}'] = count
        self.counters['keyframes_replaced'] = store.replaced
        self.counters['keyframes_evicted'] = store.evicted
        self.counters['rebuilds'] = self.map.rebuilds
        self.diagnostic_values['retired_wall_points'] = str(len(self.map.retired.points_n3))
        self.diagnostic_values['keyframes'] = str(len(store))
        self.diagnostic_values['keyframe_store_mb'] = f'{store.nbytes / 1e6:.1f}'

    # ---------------------------------------------------------------- output
    def _publish_if_new(self) -> None:
        """Publish when the map moved, not while a rebuild runs (after a load the live TSDF is
        still empty; after a correction it is still in the old frame): its swap moves the map."""
        try:
            self.map.poll()
        except InputError as err:
            self.warn('rebuild_failed', str(err))
        self.diagnostic_values['rebuilding'] = str(self.map.rebuilding).lower()
        if self.map.revision != self._published_revision and not self.map.rebuilding and self.is_active:
            self.publish_wall_points()

    def publish_wall_points(self) -> int:
        with self.timed('extraction'):
            points = self.map.wall_points()
            raw = messages.serialize(messages.points_to_cloud(points, self._latest_stamp_ns, self.world_frame))
            viewpoints_raw = messages.serialize(messages.points_to_cloud(
                self.map.viewpoints(), self._latest_stamp_ns, self.world_frame))
        self.viewpoints_pub.publish(viewpoints_raw)     # first: the estimator takes the latest with the cloud
        self.pub.publish(raw)
        self._published_revision = self.map.revision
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
            self.map.save(path)
        return f'saved {len(self.map.store)} keyframes to {path}'

    def _load(self, path: Path) -> str:
        with self.timed('load'):
            n = self.map.load(path)     # the TSDF is rebuilt in the background; its swap publishes it
        if self.map.store.keyframes:
            self._latest_stamp_ns = max(k.stamp_ns for k in self.map.store.keyframes)
        self._update_diagnostics()
        return (f'loaded {n} keyframes from {path} ({len(self.map.store)} kept, max_keyframes); the TSDF is being '
                'rebuilt in the background and published when done')

    def _reset(self) -> str:
        self.map.reset()
        self.completer.reset()
        self._update_diagnostics()
        self.publish_wall_points()  # an empty cloud: the estimator clears its perimeter
        return 'map reset: empty TSDF and keyframe store; published an empty wall cloud'


def main(args=None) -> int:
    return run(TsdfFuserNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
