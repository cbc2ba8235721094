"""perimeter_estimator: from /perimeter/wall_points, the closed room polygon on /perimeter/polygon
(PolygonStamped in map, counter-clockwise, transient_local) and /perimeter/markers, republished
whenever it changes by more than `change_tolerance_m`."""
from __future__ import annotations

import dataclasses

import numpy as np
from geometry_msgs.msg import PolygonStamped
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from ..core.errors import ConfigError, InputError
from ..core.io import messages
from ..core.navigation.grid import polygon_to_grid
from ..core.perimeter.estimator import PerimeterConfig, estimate_perimeter
from .base import GraphNode, run
from .qos import latched_qos

# Parameter descriptions of the PerimeterConfig fields exposed as ROS parameters.
CONFIG_PARAMS = {
    'z_min_m': ('bottom of the wall band above the floor (m)', (0.0, 5.0)),
    'z_max_m': ('top of the wall band above the floor (m)', (0.0, 10.0)),
    'voxel_m': ('2D grid of the culling downsampling (m)', (0.005, 0.5)),
    'alpha_per_m': ('alpha of the alpha shape: triangles with circumradius > 1/alpha dropped (1/m)', (0.01, 10.0)),
    'd_cull_m': ('points farther than this from the outer contour are culled (m)', (0.01, 5.0)),
    'alpha_fine_per_m': ('second, finer alpha letting the outside into bays and notches (1/m; 0: off, the paper)',
                         (0.0, 20.0)),
    'tour_through': ('wall tour through wall endpoints or through cluster medians (the paper)', None),
    'stub_touch_m': ('a wall ending within this of the middle of another is a stub (m)', (0.0, 2.0)),
    'stub_margin_m': ('how far from the other wall\'s ends such a stub must end (m)', (0.0, 2.0)),
    'auto_snap_min_deg': ('auto mode always snaps walls this close to a snapping angle (deg)', (0.0, 45.0)),
    'n_points': ('points kept after culling (exactly)', (16, 100000)),
    'use_culling': ('alpha-shape culling of internal walls on/off', None),
    'clusterer': ('wall clusterer: ransac or clusternet', None),
    'theta_merge_deg': ('merge walls whose normals differ by less than this (deg)', (0.1, 89.9)),
    'e_merge_m': ('merge walls whose point-to-line error is below this (m)', (0.01, 2.0)),
    'shadow_m': ('a parallel overlapping wall closer than this to a larger one is dropped (m)', (0.0, 3.0)),
    'trim_m': ('points farther than this from a wall line are left out of its refit (m)', (0.01, 1.0)),
    'orientation': ('auto, manhattan, common_angles or free', None),
    'auto_snap_deg': ('auto mode snaps walls this close to a snapping angle (deg)', (0.0, 45.0)),
    'parallel_deg': ('consecutive walls closer to parallel get an orthogonal joint (deg)', (0.0, 44.9)),
    'support_band_m': ('distance of the points counted as support of an edge (m)', (0.01, 1.0)),
}


def _polygon_change_m(a_n2: np.ndarray | None, b_n2: np.ndarray) -> float:
    """Largest distance from a vertex of either polygon to the nearest vertex of the other."""
    if a_n2 is None or len(a_n2) != len(b_n2):
        return float('inf')
    d = np.linalg.norm(a_n2[:, None, :] - b_n2[None, :, :], axis=2)
    return float(max(d.min(axis=0).max(), d.min(axis=1).max()))


class PerimeterEstimatorNode(GraphNode):
    def __init__(self, **kwargs):
        super().__init__('perimeter_estimator', **kwargs)
        defaults = PerimeterConfig()
        values = {}
        for f in dataclasses.fields(PerimeterConfig):
            if f.name in CONFIG_PARAMS:
                desc, rng = CONFIG_PARAMS[f.name]
                default = getattr(defaults, f.name)
                values[f.name] = self.param(f.name, 0.0 if default is None else default, desc, rng)
        if values.get('alpha_fine_per_m') == 0.0:
            values['alpha_fine_per_m'] = None
        try:
            self.config = PerimeterConfig(**values)
        except ConfigError as err:
            raise ValueError(f'perimeter_estimator parameters rejected: {err}') from err
        self.change_tolerance_m = self.param('change_tolerance_m', 0.02,
                                             'republish only when a corner moved more than this (m)', (0.0, 1.0))
        self.world_frame = self.param('world_frame', 'map', 'frame of the polygon')
        self.polygon_pub = self.create_publisher(
            PolygonStamped, self.param('polygon_topic', '/perimeter/polygon', 'polygon output'), latched_qos())
        self.marker_pub = self.create_publisher(
            MarkerArray, self.param('markers_topic', '/perimeter/markers', 'markers output'), latched_qos())
        self.grid_resolution_m = self.param('grid_resolution_m', 0.05, 'cell size of /perimeter/grid (m)',
                                            (0.01, 1.0))
        self.grid_wall_thickness_m = self.param('grid_wall_thickness_m', 0.15,
                                                'thickness of the occupied wall cells (m)', (0.01, 1.0))
        self.grid_pub = self.create_publisher(
            OccupancyGrid, self.param('grid_topic', '/perimeter/grid', 'occupancy grid output'), latched_qos())
        self.subscribe(PointCloud2, self.param('input_topic', '/perimeter/wall_points', 'wall points'),
                       self._on_cloud, latched_qos())
        self.polygon_n2: np.ndarray | None = None

    def _on_cloud(self, raw: bytes) -> None:
        try:
            msg = messages.deserialize(raw, messages.POINT_CLOUD2)
            points = messages.cloud_to_points(msg)
        except InputError as err:
            self.warn('bad_cloud', f'skipping wall points: {err}')
            return
        stamp_ns = messages.stamp_to_ns(msg.header.stamp)
        try:
            estimate = estimate_perimeter(points, self.config)
        except InputError as err:
            self.status_message = f'no polygon yet: {err}'
            self.warn('no_polygon', f'no polygon from {len(points)} wall points: {err}')
            self.frame_done(stamp_ns, 'failed')
            return
        for stage, ms in estimate.timings_ms.items():
            self.record_timing(stage, ms)
        self.status_message = 'ok'
        if _polygon_change_m(self.polygon_n2, estimate.polygon_n2) <= self.change_tolerance_m:
            self.frame_done(stamp_ns, 'unchanged')
            return
        self.polygon_n2 = estimate.polygon_n2
        self.polygon_pub.publish(messages.serialize(
            messages.polygon_to_msg(estimate.polygon_n2, stamp_ns, self.world_frame)))
        measured = np.array([w.measured for w in estimate.walls]) if estimate.walls else None
        self.marker_pub.publish(messages.serialize(
            messages.perimeter_markers(estimate.polygon_n2, measured, points, stamp_ns, self.world_frame)))
        grid = polygon_to_grid(estimate.polygon_n2, self.grid_resolution_m, wall_thickness_m=self.grid_wall_thickness_m)
        self.grid_pub.publish(messages.serialize(messages.grid_to_msg(
            grid.cells_hw, grid.resolution_m, grid.origin_xy_m, stamp_ns, self.world_frame)))
        self.counters['polygons_out'] += 1
        self.frame_done(stamp_ns, 'published')


def main(args=None) -> int:
    return run(PerimeterEstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
