"""Rendered views of a synthetic room from a point inside it, shared by tests that need posed depth
and labels without a whole camera path (importable from any test: tests/ is on sys.path)."""
import numpy as np
from shapely.geometry import Polygon

from perimeter_nodes.core.segmentation.data import look_pose
from perimeter_nodes.core.synthetic.render import RenderedView, render
from perimeter_nodes.core.synthetic.rooms import FloorPlan, sample_floorplan
from perimeter_nodes.core.synthetic.scene import build_scene
from perimeter_nodes.core.types import Intrinsics

INTR = Intrinsics(128.0, 128.0, 79.5, 59.5, 160, 120)


def look(position_3, yaw_rad, pitch_rad=-0.15):
    """world_T_cam of an optical frame at `position_3` looking along yaw, tilted down by pitch."""
    return look_pose(np.asarray(position_3, dtype=np.float64), yaw_rad, pitch_rad, 0.0)


def room_views(seed: int, step_deg: float, kind: str = 'rectangle') -> tuple[FloorPlan, list[tuple[np.ndarray, RenderedView]]]:
    """A clutter-free room of `kind` (rng seed) and its (world_T_cam, view) from 1.5 m above a point
    inside it, one view per step_deg of yaw. Its doors open onto the outdoors (no halls), so every
    wall the views show is the room's."""
    rng = np.random.default_rng(seed)
    plan = sample_floorplan(rng, kind)
    centre = np.array(Polygon(plan.polygon_n2).representative_point().coords[0])
    scene = build_scene(plan, rng, clutter=False, halls=False)
    views = []
    for yaw in np.radians(np.arange(0.0, 360.0, step_deg)):
        world_T_cam = look([centre[0], centre[1], 1.5], yaw)
        views.append((world_T_cam, render(scene, INTR, world_T_cam, np.random.default_rng(0))))
    return plan, views
