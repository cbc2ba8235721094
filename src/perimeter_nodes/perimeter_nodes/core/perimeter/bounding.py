"""A room seen in part stays open: the polygon is kept near what was observed.

The polygon stage closes any set of walls into a ring, extending wall lines to where they meet and
bridging gaps. Where the walls seen do not close a room (two walls of a kitchen corner, a room with
a wall never seen), that ring invents corners and walls metres from any observation, and a
navigation stack would take them for the room. Here every part of the outline is checked against
the observations: the wall points and the viewpoints (where the camera was: free space).

An outline part that stays within `open_beyond_m` of an observation everywhere is kept: a door
gap, a corner hidden behind a cupboard. A part that strays farther opens the room: that stretch of
the outline is cut back to `open_margin_m` from the observations on either side, and the cut ends
are joined by an open edge (no wall seen there).
XY of `map`, metres.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from ..types import WallSupport
from .polygon import edge_supports

SAMPLE_M = 0.05                # outline sampling step


def _runs(keep_j: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of the runs of True in keep_j."""
    edges = np.diff(np.concatenate([[0], keep_j.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def _kept_samples(d_j: np.ndarray, open_beyond_m: float, margin_m: float) -> np.ndarray:
    """Which samples of one edge stay on the outline: all but the runs farther than margin_m from
    the observations that stray farther than open_beyond_m somewhere (a door or a short hidden
    stretch stays bridged; an invented corner or wall is cut back to margin_m)."""
    keep_j = np.ones(len(d_j), bool)
    for first, last in _runs(d_j > margin_m):
        if d_j[first:last + 1].max() > open_beyond_m:
            keep_j[first:last + 1] = False
    return keep_j


def bound_to_observations(polygon_n2: np.ndarray, supports: tuple[WallSupport, ...], points_n2: np.ndarray,
                          viewpoints_n2: np.ndarray | None, *, open_beyond_m: float, margin_m: float,
                          support_band_m: float) -> tuple[np.ndarray, tuple[WallSupport, ...], bool]:
    """(polygon, supports, closed): the polygon unchanged and closed when every part of it is
    within reach of the observations, else the outline cut back to them with open edges
    (WallSupport.open) and closed False. open_beyond_m 0: never open."""
    if open_beyond_m <= 0:
        return polygon_n2, supports, True
    observed_n2 = points_n2 if viewpoints_n2 is None or len(viewpoints_n2) == 0 else \
        np.vstack([points_n2, viewpoints_n2])
    tree = cKDTree(observed_n2)
    n = len(polygon_n2)
    pieces, cut_i = [], set()         # (start, end, measured) wall parts in order around the outline
    for i in range(n):
        a_2, b_2 = polygon_n2[i], polygon_n2[(i + 1) % n]
        length_m = float(np.linalg.norm(b_2 - a_2))
        if length_m <= 1e-9:
            continue
        u_2 = (b_2 - a_2) / length_m
        t_j = np.linspace(0.0, length_m, max(2, int(np.ceil(length_m / SAMPLE_M)) + 1))
        keep_j = _kept_samples(tree.query(a_2 + t_j[:, None] * u_2)[0], open_beyond_m, margin_m)
        if not keep_j.all():
            cut_i.add(i)
        for first, last in _runs(keep_j):
            if last > first:
                pieces.append((a_2 + t_j[first] * u_2, a_2 + t_j[last] * u_2, supports[i].measured))
    if not cut_i:
        return polygon_n2, supports, True
    vertices, measured, is_open = [], [], []
    for k, (start_2, end_2, wall_measured) in enumerate(pieces):
        vertices.append(start_2)
        measured.append(wall_measured)
        is_open.append(False)
        next_start_2 = pieces[(k + 1) % len(pieces)][0]
        if np.linalg.norm(next_start_2 - end_2) > 1e-6:                  # a cut: joined by an open edge
            vertices.append(end_2)
            measured.append(False)
            is_open.append(True)
    vertices_n2 = np.array(vertices)
    ring = Polygon(vertices_n2) if len(vertices_n2) >= 3 else None
    if ring is None or not ring.is_valid or ring.area <= 0:
        # the cut outline is not a simple polygon: keep the shape, say it is open
        return polygon_n2, tuple(WallSupport(s.n_points, s.observed_length_m, s.measured, open=i in cut_i)
                                 for i, s in enumerate(supports)), False
    new_supports = edge_supports(vertices_n2, np.array(measured), points_n2, support_band_m)
    return vertices_n2, tuple(WallSupport(s.n_points, s.observed_length_m, s.measured, open=o)
                              for s, o in zip(new_supports, is_open)), False
