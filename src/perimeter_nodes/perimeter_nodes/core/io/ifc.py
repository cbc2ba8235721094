"""IFC4 of a room layout, written with ifcopenshell, so that a scan opens in BIM tools.

Project > Site > Building > Storey, holding: an IfcWall per wall (from its face, with its measured
thickness between two rooms, EXTERIOR_WALL_THICKNESS_M where only its inner face was seen), the
wall height of the scan; an IfcOpeningElement voiding its wall for each door, window and open
passage, filled by an IfcDoor or IfcWindow (passages stay open); an IfcSpace per room, its floor
polygon extruded to the wall height. Metres, `map` axes, the floor at elevation 0.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .export import DEFAULT_WALL_HEIGHT_M, EXTERIOR_WALL_THICKNESS_M

if TYPE_CHECKING:
    from ..rooms.layout import RoomLayout

OPENING_DEPTH_MARGIN_M = 0.05        # an opening's void pokes this far out of both faces of its wall


def _placement(p0_2: np.ndarray, direction_2: np.ndarray, z_m: float) -> np.ndarray:
    """4x4: local x along direction_2, local y to its left, origin p0_2 at height z_m."""
    d = direction_2 / np.linalg.norm(direction_2)
    return np.array([[d[0], -d[1], 0.0, p0_2[0]], [d[1], d[0], 0.0, p0_2[1]], [0.0, 0.0, 1.0, z_m],
                     [0.0, 0.0, 0.0, 1.0]])


def to_ifc(polygon_n2: np.ndarray, layout: 'RoomLayout | None', name: str = 'perimeter scan') -> str:
    """The IFC4 (STEP text) of `layout`; without rooms, the perimeter polygon is the one space."""

    from ifcopenshell.api import aggregate, context, feature, geometry, project, root, spatial, unit

    from ..rooms.layout import Room, RoomLayout, RoomWall
    if layout is None or not layout.rooms:
        poly = np.asarray(polygon_n2, dtype=np.float64)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
            raise InputError(f'IFC export needs rooms or a perimeter polygon of >= 3 vertices, got {poly.shape}')
        n = len(poly)
        layout = RoomLayout((Room(0, poly, tuple(RoomWall(poly[i], poly[(i + 1) % n]) for i in range(n))),),
                            layout.openings if layout is not None else (),
                            layout.wall_top_m if layout is not None else 0.0)
    height_m = layout.wall_top_m if layout.wall_top_m > 0 else DEFAULT_WALL_HEIGHT_M

    model = project.create_file(version='IFC4')
    ifc_project = root.create_entity(model, ifc_class='IfcProject', name=name)
    unit.assign_unit(model)                                    # metres
    model_context = context.add_context(model, context_type='Model')
    body = context.add_context(model, context_type='Model', context_identifier='Body', target_view='MODEL_VIEW',
                               parent=model_context)
    site = root.create_entity(model, ifc_class='IfcSite', name='site')
    building = root.create_entity(model, ifc_class='IfcBuilding', name='building')
    storey = root.create_entity(model, ifc_class='IfcBuildingStorey', name='scanned floor')
    aggregate.assign_object(model, relating_object=ifc_project, products=[site])
    aggregate.assign_object(model, relating_object=site, products=[building])
    aggregate.assign_object(model, relating_object=building, products=[storey])

    segments = layout.wall_segments(EXTERIOR_WALL_THICKNESS_M)
    walls = []
    for k, seg in enumerate(segments):
        if seg.length_m < 1e-3:
            continue
        wall = root.create_entity(model, ifc_class='IfcWall', name=f'wall {k}')
        # From p1 back to p0: the wall body lies on the local left, which is the face's right (outward).
        representation = geometry.add_wall_representation(model, context=body, length=seg.length_m, height=height_m,
                                                          thickness=seg.thickness_m)
        geometry.assign_representation(model, product=wall, representation=representation)
        geometry.edit_object_placement(model, product=wall, matrix=_placement(seg.p1_2, seg.p0_2 - seg.p1_2, 0.0),
                                       is_si=True)
        spatial.assign_container(model, relating_structure=storey, products=[wall])
        walls.append((seg, wall))

    for k, o in enumerate(layout.openings):
        if not walls or o.width_m < 1e-3:
            continue
        seg, wall = min(walls, key=lambda sw: sw[0].distance_m(o.midpoint_2))
        d_2 = (seg.p1_2 - seg.p0_2) / seg.length_m
        right_2 = np.array([d_2[1], -d_2[0]])
        ends = sorted([np.dot(o.p0_2 - seg.p0_2, d_2), np.dot(o.p1_2 - seg.p0_2, d_2)])
        # The void: from the far face back through the near one, its local left pointing into the room.
        start_2 = seg.p0_2 + ends[0] * d_2 + (seg.thickness_m + OPENING_DEPTH_MARGIN_M) * right_2
        void = root.create_entity(model, ifc_class='IfcOpeningElement', name=f'{o.kind} {k} opening')
        rep = geometry.add_wall_representation(model, context=body, length=float(ends[1] - ends[0]),
                                               height=float(o.top_m - o.bottom_m),
                                               thickness=seg.thickness_m + 2 * OPENING_DEPTH_MARGIN_M)
        geometry.assign_representation(model, product=void, representation=rep)
        geometry.edit_object_placement(model, product=void, matrix=_placement(start_2, d_2, float(o.bottom_m)),
                                       is_si=True)
        feature.add_feature(model, feature=void, element=wall)
        if o.kind == 'opening':
            continue
        filling = root.create_entity(model, ifc_class='IfcDoor' if o.kind == 'door' else 'IfcWindow',
                                     name=f'{o.kind} {k}')
        filling.OverallWidth, filling.OverallHeight = float(o.width_m), float(o.top_m - o.bottom_m)
        rep = geometry.add_wall_representation(model, context=body, length=float(ends[1] - ends[0]),
                                               height=float(o.top_m - o.bottom_m), thickness=0.05)
        geometry.assign_representation(model, product=filling, representation=rep)
        middle_2 = seg.p0_2 + ends[0] * d_2 + (seg.thickness_m / 2 + 0.025) * right_2
        geometry.edit_object_placement(model, product=filling, matrix=_placement(middle_2, d_2, float(o.bottom_m)),
                                       is_si=True)
        feature.add_filling(model, opening=void, element=filling)
        spatial.assign_container(model, relating_structure=storey, products=[filling])

    for room in layout.rooms:
        space = root.create_entity(model, ifc_class='IfcSpace', name=f'room {room.id}')
        space.LongName = f'room {room.id} ({room.area_m2:.1f} m2)'
        ring = [tuple(map(float, p)) for p in room.polygon_n2] + [tuple(map(float, room.polygon_n2[0]))]
        rep = geometry.add_slab_representation(model, context=body, depth=height_m, polyline=ring)
        geometry.assign_representation(model, product=space, representation=rep)
        geometry.edit_object_placement(model, product=space, matrix=np.eye(4), is_si=True)
        aggregate.assign_object(model, relating_object=storey, products=[space])
    return model.to_string()
