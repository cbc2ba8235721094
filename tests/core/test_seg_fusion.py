"""Geometric wall labels and TSDF fusion on rendered synthetic views of a known room."""
import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.fusion.tsdf import TsdfConfig, TsdfFuser
from perimeter_nodes.core.segmentation.geometric import GeometricSegmenter
from perimeter_nodes.core.synthetic.render import render
from perimeter_nodes.core.synthetic.rooms import sample_floorplan
from perimeter_nodes.core.synthetic.scene import build_scene
from perimeter_nodes.core.types import LABEL_FLOOR, LABEL_WALL, Intrinsics

INTR = Intrinsics(128.0, 128.0, 79.5, 59.5, 160, 120)


def look(position_3, yaw_rad, pitch_rad=-0.15):
    """world_T_cam of an optical frame at `position_3` looking along yaw, tilted down by pitch."""
    f = np.array([np.cos(yaw_rad) * np.cos(pitch_rad), np.sin(yaw_rad) * np.cos(pitch_rad), np.sin(pitch_rad)])
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, np.cross(f, r), f, position_3
    return T


@pytest.fixture(scope='module')
def room():
    rng = np.random.default_rng(21)
    plan = sample_floorplan(rng, 'rectangle')
    centre = np.array(Polygon(plan.polygon_n2).representative_point().coords[0])
    scene = build_scene(plan, rng, clutter=False)
    views = []
    for yaw in np.linspace(0, 2 * np.pi, 24, endpoint=False):
        T = look(np.array([centre[0], centre[1], 1.5]), yaw)
        views.append((T, render(scene, INTR, T, np.random.default_rng(0))))
    return plan, views


def test_geometric_labels_find_walls_and_floor(room):
    plan, views = room
    seg = GeometricSegmenter()
    inter = union = 0
    for T, view in views:
        labels = seg.segment(view.depth_hw, INTR.K_33, T)
        wall_pred, wall_gt = labels == LABEL_WALL, view.labels_hw == LABEL_WALL
        inter += (wall_pred & wall_gt).sum()
        union += (wall_pred | wall_gt).sum()
        floor_px = labels == LABEL_FLOOR
        assert (view.labels_hw[floor_px] == LABEL_FLOOR).mean() > 0.9 if floor_px.any() else True
    assert inter / union > 0.7
    assert abs(seg.floor_z_m) < 0.05  # the synthetic floor is at z = 0


def test_tsdf_wall_points_lie_on_the_walls(room):
    plan, views = room
    fuser, seg = TsdfFuser(TsdfConfig(voxel_size_m=0.04, truncation_m=0.12)), GeometricSegmenter()
    for T, view in views:
        fuser.integrate(view.depth_hw, INTR, T, seg.segment(view.depth_hw, INTR.K_33, T) == LABEL_WALL)
    points = fuser.wall_points()
    assert len(points) > 2000
    boundary = LineString(np.vstack([plan.polygon_n2, plan.polygon_n2[:1]]))
    dist = np.array([boundary.distance(Point(p[:2])) for p in points[::10]])
    assert np.percentile(dist, 95) < 0.06


def test_tsdf_rejects_mismatched_depth():
    with pytest.raises(InputError, match='camera_info says'):
        TsdfFuser().integrate(np.ones((10, 10), np.float32), INTR, np.eye(4))
    with pytest.raises(InputError):
        TsdfConfig(voxel_size_m=0.2, truncation_m=0.1)
