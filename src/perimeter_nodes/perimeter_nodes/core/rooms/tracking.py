"""Stable room ids across the updates of a live stream.

Each new layout's rooms are matched one-to-one to the previous layout's (Hungarian, on IoU, at
least MATCH_IOU); a matched room keeps its id, a new room gets the next unused id, so an id never
comes back for another room. The openings' and walls' room references follow.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from .evaluation import shape_iou, valid_shape
from .layout import Room, RoomLayout

MATCH_IOU = 0.3


class RoomTracker:
    """Keeps room ids stable over successive layouts (`update`); `removed` lists the ids the last
    update dropped."""

    def __init__(self) -> None:
        self.previous: RoomLayout | None = None
        self.next_id = 0
        self.removed: tuple[int, ...] = ()

    def reset(self) -> None:
        self.__init__()

    def restore(self, layout: RoomLayout) -> RoomLayout:
        """Continue from a saved layout, its ids kept."""
        self.previous, self.removed = layout, ()
        self.next_id = max((r.id for r in layout.rooms), default=-1) + 1
        return layout

    def update(self, layout: RoomLayout) -> RoomLayout:
        """`layout` with its rooms renumbered to the ids of the rooms they continue."""
        new_ids = {}
        old = list(self.previous.rooms) if self.previous is not None else []
        if old and layout.rooms:
            shapes_new = [valid_shape(r.polygon_n2) for r in layout.rooms]
            shapes_old = [valid_shape(r.polygon_n2) for r in old]
            iou = np.array([[shape_iou(a, b) for b in shapes_old] for a in shapes_new])
            rows, cols = linear_sum_assignment(-iou)
            new_ids = {layout.rooms[i].id: old[j].id for i, j in zip(rows, cols) if iou[i, j] >= MATCH_IOU}
        for room in layout.rooms:
            if room.id not in new_ids:
                new_ids[room.id] = self.next_id
                self.next_id += 1
            self.next_id = max(self.next_id, new_ids[room.id] + 1)

        def renumber(i):
            return None if i is None else new_ids.get(i)
        rooms = tuple(Room(new_ids[r.id], r.polygon_n2,
                           tuple(dataclasses.replace(w, room=renumber(w.room)) for w in r.walls)) for r in layout.rooms)
        openings = tuple(dataclasses.replace(o, rooms=tuple(sorted(new_ids[i] for i in o.rooms)))
                         for o in layout.openings)
        tracked = RoomLayout(tuple(sorted(rooms, key=lambda r: r.id)), openings, layout.wall_top_m)
        self.removed = tuple(sorted({r.id for r in old} - {r.id for r in tracked.rooms}))
        self.previous = tracked
        return tracked
