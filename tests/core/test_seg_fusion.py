"""Geometric wall labels and TSDF fusion on rendered synthetic views of a known room."""
import numpy as np
import pytest
from room_views import INTR, room_views
from shapely.geometry import LineString, Point

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.fusion.tsdf import TsdfConfig, TsdfFuser
from perimeter_nodes.core.segmentation.geometric import GeometricSegmenter
from perimeter_nodes.core.types import LABEL_FLOOR, LABEL_WALL



@pytest.fixture(scope='module')
def room():
    return room_views(21, 15.0)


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
