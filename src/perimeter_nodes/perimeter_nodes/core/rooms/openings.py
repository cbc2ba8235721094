"""Doors and windows from the height profile of the wall points along each room's walls.

For each edge of a room outline, the points inside the wall (from its inner face to
max_wall_thickness_m beyond) are binned by position along the wall and height. A stretch where
the wall is empty from the floor to at least door_min_height_m, with wall above, is a door; a
stretch empty from a sill to a head with wall below and above is a window. Where a surface stands
in front of the wall, inside the room (furniture), the wall behind it is unknown, not open: no
door is read there, and a window's sill may be the furniture's top. The same door seen from the two rooms it joins is merged into one.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

from .layout import Opening

if TYPE_CHECKING:
    from .segmentation import RoomsConfig

BIN_RANGE_M = (0.05, 0.15)    # bins of the height profile: finer where the cloud is denser
BIN_POINTS = 6               # a bin of wall holds about this many points
BIN_SHARE = 0.25             # a bin holds wall with at least this share of the typical bin's points
FLOOR_CLEAR_M = 0.1          # the lowest bin read (floor noise below)
WINDOW_MIN_SILL_M = 0.3      # a gap lower than this over the floor is not a window
MERGE_M = 0.4
WINDOW_OPEN = 0.75          # a window's rectangle is seen empty over this share at least (not a crack)
LINTEL_SEEN = 0.3           # a door's lintel is seen over at least this fraction of its width
FRONT_M = 0.75              # furniture hiding a wall stands this close to it (less than a corridor's width)
FRONT_SLAB_M = 0.2          # depth of the slabs in which a surface in front of a wall is looked for


def true_runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True in a 1D bool array."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b)) for a, b in edges.reshape(-1, 2)]


def _bridged(flags: np.ndarray) -> np.ndarray:
    """flags with each single False between two Trues set (a bin that a sparse or noisy cloud
    filled by chance does not split an opening)."""
    out = flags.copy()
    out[1:-1] |= flags[:-2] & flags[2:]
    return out


def _edge_openings(a_2: np.ndarray, b_2: np.ndarray, uv_n2: np.ndarray, z_n: np.ndarray, top_m: float,
                   config: 'RoomsConfig') -> list[Opening]:
    length = float(np.linalg.norm(b_2 - a_2))
    if length < config.window_min_width_m + 0.2:
        return []
    d_2 = (b_2 - a_2) / length
    n_2 = np.array([d_2[1], -d_2[0]])                 # out of the room
    rel = uv_n2 - a_2
    s, dist = rel @ d_2, rel @ n_2
    along = (s > 0.0) & (s < length) & (z_n > FLOOR_CLEAR_M) & (z_n < top_m)
    in_wall = along & (dist > -0.03) & (dist < config.max_wall_thickness_m + 0.03)
    density_per_m2 = in_wall.sum() / (length * (top_m - FLOOR_CLEAR_M))
    bin_m = float(np.clip(np.sqrt(BIN_POINTS / max(density_per_m2, 1e-6)), *BIN_RANGE_M))
    n_s, n_z = int(np.ceil(length / bin_m)), int(np.ceil((top_m - FLOOR_CLEAR_M) / bin_m))
    if n_s < 2 or n_z < 4:
        return []

    def occupancy(sel: np.ndarray) -> np.ndarray:
        """Bins with points: at least 2 and BIN_SHARE of the typical bin's count, and a neighbour above
        or below (stray points, of which a wall cloud has some, make neither)."""
        counts = np.zeros((n_s, n_z), dtype=np.int32)
        i = np.clip((s[sel] / bin_m).astype(int), 0, n_s - 1)
        j = np.clip(((z_n[sel] - FLOOR_CLEAR_M) / bin_m).astype(int), 0, n_z - 1)
        np.add.at(counts, (i, j), 1)
        busy = counts[counts > 0]
        occ = counts >= max(2.0, BIN_SHARE * float(np.median(busy))) if len(busy) else counts > 0
        vertical = np.zeros_like(occ)
        vertical[:, 1:] |= occ[:, :-1]
        vertical[:, :-1] |= occ[:, 1:]
        return occ & vertical

    def span(i0: int, i1: int) -> tuple[np.ndarray, np.ndarray]:
        """The ends of the opening over bins [i0, i1): the edges lie in the part-open bins beside."""
        s0, s1 = max((i0 - 0.5) * bin_m, 0.0), min((i1 + 0.5) * bin_m, length)
        return a_2 + s0 * d_2, a_2 + s1 * d_2

    wall = occupancy(in_wall)
    # A surface standing in front of the wall (furniture) hides it: there the wall is unknown, not
    # open. A surface: points at one depth (in one of overlapping slabs), where stray points scatter.
    hidden = np.zeros_like(wall)
    for near_m in np.arange(0.1, FRONT_M - FRONT_SLAB_M + 1e-6, FRONT_SLAB_M / 2):
        hidden |= occupancy(along & (dist < -near_m) & (dist > -near_m - FRONT_SLAB_M))
    hidden[:, 1:] |= hidden[:, :-1]
    hidden &= ~wall
    solid = wall | hidden
    z_bins = FLOOR_CLEAR_M + np.arange(n_z) * bin_m          # bottom of each bin
    door_bins = int(np.ceil((config.door_min_height_m - FLOOR_CLEAR_M) / bin_m))
    min_bins = int(np.ceil(config.window_min_width_m / bin_m))
    out = []

    # Doors: columns open (seen empty) from the floor to at least door_min_height_m, with wall above
    # over at least LINTEL_SEEN of them (a sparse cloud leaves some columns of a low lintel empty).
    first_up = np.where(solid.any(axis=1), solid.argmax(axis=1), n_z)
    lintel = wall.any(axis=1) & (first_up < n_z) & wall[np.arange(n_s), np.minimum(first_up, n_z - 1)]
    is_door = np.zeros(n_s, dtype=bool)
    for i0, i1 in true_runs(_bridged(first_up >= door_bins)):
        wide_m = (i1 - i0) * bin_m
        if lintel[i0:i1].mean() >= LINTEL_SEEN and config.door_width_m[0] <= wide_m <= config.door_width_m[1]:
            is_door[i0:i1] = True
            head = float(z_bins[int(np.median(first_up[i0:i1][lintel[i0:i1]]))])
            out.append(Opening('door', *span(i0, i1), 0.0, head))

    # Windows: per column, the longest stretch seen empty with wall or hidden wall below and wall above.
    sill_j, head_j = np.full(n_s, -1), np.full(n_s, -1)
    for i in np.flatnonzero(~is_door):
        filled = np.flatnonzero(solid[i])
        if len(filled) < 2:
            continue
        gaps = np.diff(filled)
        k = int(np.argmax(gaps))
        if gaps[k] - 1 >= min_bins and wall[i, filled[k + 1]]:
            sill_j[i], head_j[i] = filled[k] + 1, filled[k + 1]
    for i0, i1 in true_runs(_bridged(sill_j >= 0) & ~is_door):
        seen = sill_j[i0:i1] >= 0
        sill, head = int(np.median(sill_j[i0:i1][seen])), int(np.median(head_j[i0:i1][seen]))
        trim = 1 if i1 - i0 >= 5 else 0                      # the columns at the jambs may hold some
        open_share = float((~solid[i0 + trim:i1 - trim, sill:head]).mean()) if head > sill else 0.0
        if (i1 - i0 >= min_bins and head - sill >= min_bins and z_bins[sill] >= WINDOW_MIN_SILL_M
                and open_share >= WINDOW_OPEN):
            out.append(Opening('window', *span(i0, i1),
                               float(z_bins[sill]), float(z_bins[head])))
    return out


def find_openings(rooms_uv: list[np.ndarray], uv_n2: np.ndarray, z_n: np.ndarray, top_m: float,
                  config: 'RoomsConfig') -> list[Opening]:
    """Doors and windows along every edge of the ccw room outlines (uv metres, heights above the floor)."""
    out = []
    for outline in rooms_uv:
        lo, hi = outline.min(axis=0) - 1.2, outline.max(axis=0) + 1.2
        near = np.all((uv_n2 >= lo) & (uv_n2 <= hi), axis=1)
        for i in range(len(outline)):
            out += _edge_openings(outline[i], outline[(i + 1) % len(outline)], uv_n2[near], z_n[near], top_m, config)
    return out


def merge_openings(openings: list[Opening]) -> list[Opening]:
    """One opening per place: openings of the same kind whose midpoints are within MERGE_M and whose
    directions agree are averaged (the two faces of a wall see the same door)."""
    merged: list[list[Opening]] = []
    for o in openings:
        d = (o.p1_2 - o.p0_2) / max(o.width_m, 1e-9)
        for group in merged:
            g = group[0]
            e = (g.p1_2 - g.p0_2) / max(g.width_m, 1e-9)
            if g.kind == o.kind and np.linalg.norm(g.midpoint_2 - o.midpoint_2) < MERGE_M and abs(np.dot(d, e)) > 0.9:
                group.append(o)
                break
        else:
            merged.append([o])
    out = []
    for group in merged:
        ref = group[0].p1_2 - group[0].p0_2
        ends = [(o.p0_2, o.p1_2) if np.dot(o.p1_2 - o.p0_2, ref) > 0 else (o.p1_2, o.p0_2) for o in group]
        p0 = np.mean([e[0] for e in ends], axis=0)
        p1 = np.mean([e[1] for e in ends], axis=0)
        out.append(Opening(group[0].kind, p0, p1, float(np.mean([o.bottom_m for o in group])),
                           float(np.mean([o.top_m for o in group]))))
    return out


def rooms_beside(opening: Opening, room_labels: np.ndarray,
                 cells: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], max_thickness_m: float
                 ) -> tuple[int, ...]:
    """Ids of the rooms on either side of an opening (uv metres): the room labels (id + 1; 0 none)
    found stepping out from its midpoint across it, on each side, up to a wall thickness and 0.5 m."""
    d = (opening.p1_2 - opening.p0_2) / max(opening.width_m, 1e-9)
    n = np.array([d[1], -d[0]])
    steps = np.arange(0.02, max_thickness_m + 0.5, 0.02)
    found = set()
    for sign in (1.0, -1.0):
        probes = opening.midpoint_2 + sign * steps[:, None] * n
        rows, cols = cells(probes)
        hits = room_labels[rows, cols]
        hits = hits[hits > 0]
        if len(hits):
            found.add(int(hits[0]) - 1)
    return tuple(sorted(found))
