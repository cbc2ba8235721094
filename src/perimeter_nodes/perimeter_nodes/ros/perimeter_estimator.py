"""perimeter_estimator: from /perimeter/wall_points, the closed room polygon on /perimeter/polygon
(PolygonStamped in map, counter-clockwise, transient_local) and /perimeter/markers, republished
whenever it changes by more than `change_tolerance_m`, at most once per `publish_period_s`.
The latest /perimeter/viewpoints (the fuser's camera centres) keep the room around the camera's
path: a wall the points miss is placed at least `viewpoint_clearance_m` beyond it. A cloud whose
`visible` field is set on every point (the RGB-only floor scan's walls, each seen unhidden from a
viewpoint) is not alpha-culled (`culling` in /diagnostics).

Walls that the new estimate barely moves and whose support grew little keep their place
(core/perimeter/tracking.py, `hold_walls`). The markers show each wall's support: measured walls
solid, inferred walls dashed, corner spheres (red measured, orange inferred), a text per wall.
`~/save`, `~/load`, `~/reset` save, load or clear the published perimeter; a reset (or an empty
wall cloud, which the fuser publishes on its own reset) publishes an empty polygon and clears
the markers; the grid keeps its last map until the next polygon.

Rooms: at most once per `rooms_period_s`, the wall cloud is split into rooms, doors, windows and
passages (core/rooms), inside the perimeter last published (it closes walls the scan did not see);
each room is published on /perimeter/rooms as a PolygonInstanceStamped
(id = room id, stable across updates; transient_local, so a late subscriber gets every room; a
room that is gone is published once more with an empty polygon), and the rooms, their names and
the openings are drawn in /perimeter/markers."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PolygonInstanceStamped, PolygonStamped
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from ..core.errors import InputError
from ..core.io import messages
from ..core.navigation.grid import keepout_mask, polygon_to_grid
from ..core.perimeter.estimator import PerimeterConfig, estimate_perimeter, split_viewpoints
from ..core.perimeter.tracking import HoldConfig, TrackedPerimeter, track
from ..core.rooms.layout import RoomLayout
from ..core.rooms.segmentation import RoomsConfig, find_rooms
from ..core.rooms.tracking import RoomTracker
from ..core.state import StateError, atomic_write_bytes, read_state_bytes
from .base import FrameStatus, GraphNode, run
from .qos import ROOMS_HISTORY, latched_qos
from .state_services import StateServices

STATE_FILE = 'perimeter_estimator.json'
STATE_FORMAT = 'perimeter-estimate-1'


def _polygon_change_m(a_n2: np.ndarray | None, b_n2: np.ndarray) -> float:
    """Largest distance from a vertex of either polygon to the nearest vertex of the other."""
    if a_n2 is None or len(a_n2) != len(b_n2):
        return float('inf')
    d = np.linalg.norm(a_n2[:, None, :] - b_n2[None, :, :], axis=2)
    return float(max(d.min(axis=0).max(), d.min(axis=1).max()))


class PerimeterEstimatorNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('perimeter_estimator', **kwargs)
        self.config = self.declare_config(PerimeterConfig)
        self.change_tolerance_m = self.param('change_tolerance_m', 0.02,
                                             'republish only when a corner moved more than this (m)', (0.0, 1.0))
        self.world_frame = self.param('world_frame', 'map', 'frame of the polygon')
        self.topics = {
            'polygon': self.param('polygon_topic', '/perimeter/polygon', 'polygon output'),
            'markers': self.param('markers_topic', '/perimeter/markers', 'markers output'),
            'grid': self.param('grid_topic', '/perimeter/grid', 'occupancy grid output'),
            'keepout': self.param('keepout_topic', '/perimeter/keepout_mask',
                                  "Nav2 keepout filter mask: outside the perimeter occupied, inside free"),
            'input': self.param('input_topic', '/perimeter/wall_points', 'wall points'),
            'viewpoints': self.param('viewpoints_topic', '/perimeter/viewpoints',
                                     'camera centres of the fused keyframes'),
            'rooms': self.param('rooms_topic', '/perimeter/rooms', 'rooms output (one PolygonInstanceStamped each)')}
        self.rooms_config = self.declare_config(RoomsConfig)
        self.rooms_period_s = self.param('rooms_period_s', 2.0, 'at most one room split per this period (s; 0: no '
                                         'rooms)', (0.0, 600.0))
        self.grid_resolution_m = self.param('grid_resolution_m', 0.05, 'cell size of /perimeter/grid (m)',
                                            (0.01, 1.0))
        self.grid_wall_thickness_m = self.param('grid_wall_thickness_m', 0.15,
                                                'thickness of the occupied wall cells (m)', (0.01, 1.0))
        self.hold = self.declare_config(HoldConfig)
        self.publish_period_s = self.param('publish_period_s', 0.0, 'at most one estimate per this period '
                                           '(s; 0: one per wall-point cloud)', (0.0, 60.0))
        self.state_services = StateServices(self, STATE_FILE, save=self._save, load=self._load, reset=self._reset,
                                            revision=lambda: self._revision)

    def configure_resources(self) -> None:
        """No perimeter yet (the saved one with `load_on_start`), the publishers, subscriptions,
        estimate timer and services."""
        self.tracked: TrackedPerimeter | None = None
        self.polygon_n2: np.ndarray | None = None  # the polygon last published
        self.viewpoints_n2: np.ndarray | None = None   # XY of the latest viewpoints, None before any
        self.camera_z_m: float | None = None            # their median height in `map`
        self._pending: bytes | None = None
        self._revision = 0
        self.layout: RoomLayout | None = None     # the rooms last published
        self.room_tracker = RoomTracker()
        self._rooms_due_ns = 0                     # the clock time the next room split may run at
        self._unsplit: tuple[np.ndarray, int] | None = None
        self.polygon_pub = self.create_publisher(PolygonStamped, self.topics['polygon'], latched_qos())
        self.marker_pub = self.create_publisher(MarkerArray, self.topics['markers'], latched_qos())
        self.grid_pub = self.create_publisher(OccupancyGrid, self.topics['grid'], latched_qos())
        self.keepout_pub = self.create_publisher(OccupancyGrid, self.topics['keepout'], latched_qos())
        self.rooms_pub = self.create_publisher(PolygonInstanceStamped, self.topics['rooms'], latched_qos(ROOMS_HISTORY))
        self.subscribe(PointCloud2, self.topics['input'], self._on_cloud, latched_qos())
        self.subscribe(PointCloud2, self.topics['viewpoints'], self._on_viewpoints, latched_qos())
        if self.publish_period_s > 0:
            self.create_timer(self.publish_period_s, self._process_pending)
        self.state_services.start()

    def _on_cloud(self, raw: bytes) -> None:
        if self.publish_period_s == 0:
            self._process(raw)
            return
        if self._pending is not None:
            self.frame_done(self._stamp_of(self._pending), FrameStatus.SUPERSEDED)
        self._pending = raw

    def _on_viewpoints(self, raw: bytes) -> None:
        try:
            viewpoints_n3 = messages.cloud_to_points(messages.deserialize(raw, messages.POINT_CLOUD2))
        except InputError as err:
            self.warn('bad_viewpoints', f'keeping the previous viewpoints: {err}')
            return
        self.viewpoints_n2, self.camera_z_m = split_viewpoints(viewpoints_n3)
        self.diagnostic_values['viewpoints'] = str(len(viewpoints_n3))

    @staticmethod
    def _stamp_of(raw: bytes) -> int:
        try:
            return messages.stamp_to_ns(messages.deserialize(raw, messages.POINT_CLOUD2).header.stamp)
        except InputError:
            return 0

    def _process_pending(self) -> None:
        if not self.is_active:          # deactivated: the cloud waits for the next activation
            return
        raw, self._pending = self._pending, None
        if raw is not None:
            self._process(raw)

    def _process(self, raw: bytes) -> None:
        try:
            msg = messages.deserialize(raw, messages.POINT_CLOUD2)
            points = messages.cloud_to_points(msg)
        except InputError as err:
            self.warn('bad_cloud', f'skipping wall points: {err}')
            return
        stamp_ns = messages.stamp_to_ns(msg.header.stamp)
        if len(points) == 0:  # the fuser was reset
            if self.tracked is not None:
                self._clear(stamp_ns)
            self.frame_done(stamp_ns, FrameStatus.CLEARED)
            return
        try:
            visible = messages.cloud_all_visible(msg)
            self.diagnostic_values['culling'] = 'off (visible walls)' if visible else \
                ('alpha' if self.config.use_culling else 'off')
            estimate = estimate_perimeter(points, self.config, viewpoints_n2=self.viewpoints_n2, visible=visible,
                                          camera_z_m=self.camera_z_m)
        except InputError as err:
            self.status_message = f'no polygon yet: {err}'
            self.warn('no_polygon', f'no polygon from {len(points)} wall points: {err}')
            self.frame_done(stamp_ns, FrameStatus.FAILED)
            return
        for stage, ms in estimate.timings_ms.items():
            self.record_timing(stage, ms)
        self.status_message = 'ok'
        tracked = track(self.tracked, estimate, points[:, :2], stamp_ns, self.hold)
        changed = _polygon_change_m(self.polygon_n2, tracked.polygon_n2) > self.change_tolerance_m
        if changed:
            try:
                self._publish(tracked, points, stamp_ns)
            except InputError as err:
                self.warn('publish_failed', f'nothing published for the cloud at {stamp_ns} ns: {err}')
                self.frame_done(stamp_ns, FrameStatus.FAILED)
                return
        self.tracked = tracked          # the state follows what was published (or changed too little to be)
        self._revision += 1
        self._update_rooms(points, stamp_ns)
        self.diagnostic_values['walls_held'] = f'{tracked.held}/{len(tracked.walls)}'
        self.frame_done(stamp_ns, FrameStatus.PUBLISHED if changed else FrameStatus.UNCHANGED)

    def _update_rooms(self, points_n3: np.ndarray, stamp_ns: int, force: bool = False) -> None:
        """Split the wall cloud into rooms when due (or `force`d); publish the rooms (the gone ones
        empty) and the markers. A cloud not split waits in `_unsplit` for a save."""
        now_ns = self.get_clock().now().nanoseconds
        if self.rooms_period_s <= 0:
            return
        if now_ns < self._rooms_due_ns and not force:
            self._unsplit = (points_n3, stamp_ns)
            return
        self._unsplit = None
        self._rooms_due_ns = now_ns + int(self.rooms_period_s * 1e9)
        try:
            with self.timed('rooms'):
                layout = self.room_tracker.update(find_rooms(
                    points_n3, self.rooms_config, viewpoints_n2=self.viewpoints_n2,
                    outline_n2=None if self.tracked is None else self.tracked.polygon_n2))
        except InputError as err:
            self.warn('no_rooms', f'no rooms from {len(points_n3)} wall points: {err}')
            return
        self._publish_rooms(layout, stamp_ns)
        if self.tracked is not None:        # the markers draw the rooms too
            self.marker_pub.publish(self._markers(self.tracked, points_n3, stamp_ns))

    def _publish_rooms(self, layout: RoomLayout, stamp_ns: int) -> None:
        for room in layout.rooms:
            self.rooms_pub.publish(messages.serialize(messages.room_to_msg(room.polygon_n2, room.id, stamp_ns,
                                                                           self.world_frame)))
        for room_id in self.room_tracker.removed:
            self.rooms_pub.publish(messages.serialize(messages.room_to_msg(np.zeros((0, 2)), room_id, stamp_ns,
                                                                           self.world_frame)))
        self.layout = layout
        self.diagnostic_values['rooms'] = str(len(layout.rooms))
        self.diagnostic_values['openings'] = ', '.join(f'{sum(o.kind == k for o in layout.openings)} {k}s'
                                                       for k in ('door', 'window', 'opening'))

    def _markers(self, tracked: TrackedPerimeter, points_n3: np.ndarray | None, stamp_ns: int) -> bytes:
        """The serialized markers of a perimeter's support, with the rooms and openings last found."""
        return messages.serialize(messages.support_markers(
            tracked.polygon_n2, np.array([w.measured for w in tracked.walls]), [w.describe() for w in tracked.walls],
            np.array([c.measured for c in tracked.corners]), points_n3, stamp_ns, self.world_frame,
            viewpoints_n2=self.viewpoints_n2, layout=self.layout))

    def _outputs(self, tracked: TrackedPerimeter, points_n3: np.ndarray | None, stamp_ns: int) -> tuple[bytes, ...]:
        """The serialized polygon, markers, grid and keepout mask of a perimeter: all made before any is published,
        so that a failure publishes none of them (InputError)."""
        polygon_raw = messages.serialize(messages.polygon_to_msg(tracked.polygon_n2, stamp_ns, self.world_frame))
        markers_raw = self._markers(tracked, points_n3, stamp_ns)
        grid = polygon_to_grid(tracked.polygon_n2, self.grid_resolution_m, wall_thickness_m=self.grid_wall_thickness_m,
                               open_edges_n=np.array([w.open for w in tracked.walls], bool))
        if grid.resolution_m != self.grid_resolution_m:
            self.warn('grid_coarsened', f'the grid at {self.grid_resolution_m} m would be too large: published at '
                                        f'{grid.resolution_m:.3f} m')
        grid_raw = messages.serialize(messages.grid_to_msg(grid.cells_hw, grid.resolution_m, grid.origin_xy_m,
                                                           stamp_ns, self.world_frame))
        mask = keepout_mask(grid)
        mask_raw = messages.serialize(messages.grid_to_msg(mask.cells_hw, mask.resolution_m, mask.origin_xy_m,
                                                           stamp_ns, self.world_frame))
        return polygon_raw, markers_raw, grid_raw, mask_raw

    def _publish(self, tracked: TrackedPerimeter, points_n3: np.ndarray | None, stamp_ns: int) -> None:
        """Publish a perimeter's polygon, markers and grid, all or (InputError) none."""
        polygon_raw, markers_raw, grid_raw, mask_raw = self._outputs(tracked, points_n3, stamp_ns)
        self.polygon_n2 = tracked.polygon_n2
        self.diagnostic_values['closed'] = str(tracked.closed).lower()
        if not tracked.closed:
            self.status_message = 'the walls seen do not close the room: open edges mark where no wall was seen'
        self.polygon_pub.publish(polygon_raw)
        self.marker_pub.publish(markers_raw)
        self.grid_pub.publish(grid_raw)
        self.keepout_pub.publish(mask_raw)
        self.counters['polygons_out'] += 1

    def _clear(self, stamp_ns: int) -> None:
        """No perimeter: an empty polygon and no markers (the grid keeps its last map)."""
        self.tracked, self.polygon_n2 = None, None
        self._revision += 1
        empty = np.zeros((0, 2))
        if self.layout is not None:
            for room in self.layout.rooms:
                self.rooms_pub.publish(messages.serialize(messages.room_to_msg(empty, room.id, stamp_ns,
                                                                               self.world_frame)))
        self.layout = None
        self.room_tracker.reset()
        self._rooms_due_ns, self._unsplit = 0, None
        self.polygon_pub.publish(messages.serialize(messages.polygon_to_msg(empty, stamp_ns, self.world_frame)))
        self.marker_pub.publish(messages.serialize(messages.support_markers(empty, [], [], [], None, stamp_ns,
                                                                            self.world_frame)))

    # ---------------------------------------------------------------- state
    def _save(self, path: Path) -> str:
        if self.tracked is None:
            raise StateError('no perimeter to save yet: wait for the first polygon (or ~/load one)')
        if self._unsplit is not None:       # the rooms of the latest walls
            self._update_rooms(*self._unsplit, force=True)
        rooms = {'layout': self.layout.to_json()} if self.layout is not None else {}
        atomic_write_bytes(path, json.dumps({'format': STATE_FORMAT, **self.tracked.to_json(), **rooms}).encode())
        return f'saved a {len(self.tracked.polygon_n2)}-corner perimeter to {path}'

    def _load(self, path: Path) -> str:
        try:
            doc = json.loads(read_state_bytes(path))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise StateError(f'the state file {path} is corrupt (not JSON: {err}); delete it or save again') from err
        if not isinstance(doc, dict) or doc.get('format') != STATE_FORMAT:
            raise StateError(f'the state file {path} is not a saved perimeter (format {STATE_FORMAT!r} expected); '
                             'delete it or save again')
        tracked = TrackedPerimeter.from_json(doc, str(path))
        try:
            layout = RoomLayout.from_json(doc['layout']) if 'layout' in doc else None
        except (KeyError, TypeError, ValueError) as err:
            raise StateError(f'the rooms in {path} are malformed ({err!r}); delete the file or save again') from err
        if layout is not None:
            self._publish_rooms(self.room_tracker.restore(layout), tracked.stamp_ns)
        try:
            self._publish(tracked, None, tracked.stamp_ns)
        except InputError as err:
            raise StateError(f'the perimeter in {path} cannot be published ({err}); the node keeps its own') from err
        self.tracked = tracked
        self._revision += 1
        return f'loaded a {len(self.tracked.polygon_n2)}-corner perimeter from {path} and published it'

    def _reset(self) -> str:
        self._pending = None
        self._clear(self.get_clock().now().nanoseconds)
        return 'perimeter reset: published an empty polygon and cleared the markers'


def main(args=None) -> int:
    return run(PerimeterEstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
