"""Where a camera may walk: the room minus clearances around walls, partitions and furniture (2D, `map`)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import MultiLineString, Polygon

from .rooms import FloorPlan

WALL_CLEARANCE_M = 0.65         # the planner keeps this far from walls; smoothing may cut 0.1 m of it
PARTITION_CLEARANCE_M = 0.6     # from interior walls (their doorways are >= 1.35 m wide)
FURNITURE_CLEARANCE_M = 0.35


def free_space_parts(plan: FloorPlan, obstacles_m2: Sequence[np.ndarray] = (), margin_m: float = 0.0) -> list[Polygon]:
    """The walkable region as its connected parts, largest first.

    obstacles_m2: furniture footprints, each an (m, 2) polygon in `map` metres; margin_m: extra
    clearance added to every clearance (to find necks narrower than 2 * margin_m).
    """
    region = Polygon(plan.polygon_n2).buffer(-(WALL_CLEARANCE_M + margin_m), join_style='mitre')
    if len(plan.interior_walls_k22):
        partitions = MultiLineString(list(plan.interior_walls_k22))
        region = region.difference(partitions.buffer(PARTITION_CLEARANCE_M + margin_m))
    if len(obstacles_m2):
        footprints = shapely.union_all([Polygon(o) for o in obstacles_m2])
        region = region.difference(footprints.buffer(FURNITURE_CLEARANCE_M + margin_m))
    parts = [p for p in shapely.get_parts(region) if isinstance(p, Polygon) and p.area > 1e-3]
    return sorted(parts, key=lambda p: -p.area)


def segments_within(region: Polygon, starts_k2: np.ndarray, ends_k2: np.ndarray) -> np.ndarray:
    """(k,) bool: the segment start_k -> end_k lies in `region` (vectorised)."""
    lines = shapely.linestrings(np.stack([starts_k2, ends_k2], axis=1))
    return shapely.covers(region, lines)


def segment_blocked_by(walls_k22: np.ndarray, starts_k2: np.ndarray, ends_k2: np.ndarray) -> np.ndarray:
    """(k,) bool: the segment start_k -> end_k crosses one of the (w, 2, 2) wall segments."""
    if len(walls_k22) == 0:
        return np.zeros(len(starts_k2), dtype=bool)
    walls = MultiLineString(list(walls_k22))
    return shapely.intersects(shapely.linestrings(np.stack([starts_k2, ends_k2], axis=1)), walls)


def line_of_sight_region(plan: FloorPlan) -> Polygon:
    """The room grown by 1 cm, so that sight lines ending on a wall still count as inside."""
    return Polygon(plan.polygon_n2).buffer(0.01, join_style='mitre')

