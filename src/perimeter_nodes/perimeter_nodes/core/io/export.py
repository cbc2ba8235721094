"""Exports of a perimeter, with its rooms and openings where it has them, for downstream tools:
GeoJSON (web, GIS), SVG (drawing), DXF (CAD, with ezdxf), IFC4 (BIM, with ifcopenshell), nav2-vo
(the parameters of Nav2's Vector Object Server, Nav2 1.5 and later). Coordinates stay metres in
`map`; SVG flips y so the picture reads like the top-down view.

Layers (DXF layers, SVG groups, GeoJSON "kind"): PERIMETER (the outer polygon), ROOMS (a closed
polygon per room, its id as a label in ROOM_NAMES), WALLS (each room's wall faces), DOORS, WINDOWS
and OPENINGS (a line across each).
"""
from __future__ import annotations

import io
import json
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from ..rooms.layout import RoomLayout

FORMATS = ('geojson', 'svg', 'dxf', 'ifc', 'nav2-vo')
OPENING_LAYERS = {'door': 'DOORS', 'window': 'WINDOWS', 'opening': 'OPENINGS'}
EXTERIOR_WALL_THICKNESS_M = 0.2      # what an exterior wall is drawn with where only its inner face was seen
DEFAULT_WALL_HEIGHT_M = 2.5          # IFC walls of a layout that carries no wall height


def _check(polygon_n2: np.ndarray) -> np.ndarray:
    poly = np.asarray(polygon_n2, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise InputError(f'export needs a polygon of >= 3 finite (x, y) vertices, got shape {poly.shape}')
    return poly


def _ring(polygon_n2: np.ndarray) -> list[list[float]]:
    return [[float(x), float(y)] for x, y in polygon_n2] + [[float(polygon_n2[0, 0]), float(polygon_n2[0, 1])]]


def to_geojson(polygon_n2: np.ndarray, properties: dict | None = None, layout: 'RoomLayout | None' = None) -> str:
    """A FeatureCollection: the perimeter (a Polygon, its ring closed and counter-clockwise as RFC 7946
    asks), then a Polygon per room and a LineString per opening, each with its "kind"."""
    poly = _check(polygon_n2)
    features = [{'type': 'Feature', 'geometry': {'type': 'Polygon', 'coordinates': [_ring(poly)]},
                 'properties': {'kind': 'perimeter', **dict(properties or {})}}]
    if layout is not None:
        for room in layout.rooms:
            features.append({'type': 'Feature', 'geometry': {'type': 'Polygon',
                                                             'coordinates': [_ring(_check(room.polygon_n2))]},
                             'properties': {'kind': 'room', 'id': room.id, 'area_m2': round(room.area_m2, 3)}})
        for o in layout.openings:
            features.append({'type': 'Feature',
                             'geometry': {'type': 'LineString', 'coordinates': [list(map(float, o.p0_2)),
                                                                                list(map(float, o.p1_2))]},
                             'properties': {'kind': o.kind, 'bottom_m': o.bottom_m, 'top_m': o.top_m,
                                            'width_m': round(o.width_m, 3), 'rooms': list(o.rooms)}})
    return json.dumps({'type': 'FeatureCollection', 'features': features}, indent=1)


def to_svg(polygon_n2: np.ndarray, layout: 'RoomLayout | None' = None, px_per_m: float = 100.0,
           margin_m: float = 0.5) -> str:
    """An SVG drawing, 1 m = `px_per_m` user units, y up in the picture: a group per layer."""
    poly = _check(polygon_n2)
    everything = [poly] + ([r.polygon_n2 for r in layout.rooms] if layout is not None else [])
    lo = np.min([p.min(axis=0) for p in everything], axis=0) - margin_m
    hi = np.max([p.max(axis=0) for p in everything], axis=0) + margin_m
    w, h = (hi - lo) * px_per_m

    def px(p) -> tuple[float, float]:
        return (float(p[0] - lo[0]) * px_per_m, float(hi[1] - p[1]) * px_per_m)

    def xy(p) -> str:
        return '{:.1f},{:.1f}'.format(*px(p))

    def line(a, b) -> str:
        (x1, y1), (x2, y2) = px(a), px(b)
        return f'<line x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}"/>'

    stroke = 0.05 * px_per_m
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0f}" height="{h:.0f}" viewBox="0 0 {w:.1f} {h:.1f}">',
           f'  <g id="PERIMETER"><polygon points="{" ".join(xy(p) for p in poly)}" fill="#dfe9f5" '
           f'stroke="#1f4e8c" stroke-width="{stroke:.1f}"/></g>']
    if layout is not None:
        out.append('  <g id="ROOMS" fill="#f4f0e6" stroke="none">')
        out += [f'    <polygon id="room_{r.id}" points="{" ".join(xy(p) for p in r.polygon_n2)}"/>' for r in layout.rooms]
        out.append('  </g>')
        out.append(f'  <g id="WALLS" stroke="#333333" stroke-width="{stroke:.1f}">')
        out += ['    ' + line(w_.p0_2, w_.p1_2) for r in layout.rooms for w_ in r.walls]
        out.append('  </g>')
        colours = {'door': '#c0392b', 'window': '#2980b9', 'opening': '#8e44ad'}
        for kind, layer in OPENING_LAYERS.items():
            out.append(f'  <g id="{layer}" stroke="{colours[kind]}" stroke-width="{2 * stroke:.1f}">')
            out += ['    ' + line(o.p0_2, o.p1_2) for o in layout.openings if o.kind == kind]
            out.append('  </g>')
        out.append(f'  <g id="ROOM_NAMES" font-size="{0.3 * px_per_m:.0f}" text-anchor="middle">')
        for r in layout.rooms:
            x, y = px(np.mean(r.polygon_n2, axis=0))
            out.append(f'    <text x="{x:.1f}" y="{y:.1f}">room {r.id}</text>')
        out.append('  </g>')
    return '\n'.join(out) + '\n</svg>\n'


def to_dxf(polygon_n2: np.ndarray, layout: 'RoomLayout | None' = None) -> str:
    """A DXF (R2010, units metres) drawn with ezdxf: closed polylines on PERIMETER and ROOMS, lines
    on WALLS, DOORS, WINDOWS and OPENINGS, room labels on ROOM_NAMES."""
    import ezdxf
    from ezdxf import units
    poly = _check(polygon_n2)
    doc = ezdxf.new('R2010')
    doc.units = units.M
    colours = {'PERIMETER': 5, 'ROOMS': 8, 'WALLS': 7, 'DOORS': 1, 'WINDOWS': 4, 'OPENINGS': 6, 'ROOM_NAMES': 3}
    for name, colour in colours.items():
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()
    msp.add_lwpolyline([tuple(map(float, p)) for p in poly], close=True, dxfattribs={'layer': 'PERIMETER'})
    if layout is not None:
        for room in layout.rooms:
            msp.add_lwpolyline([tuple(map(float, p)) for p in room.polygon_n2], close=True,
                               dxfattribs={'layer': 'ROOMS'})
            msp.add_text(f'room {room.id}', height=0.25, dxfattribs={'layer': 'ROOM_NAMES'}).set_placement(
                tuple(map(float, np.mean(room.polygon_n2, axis=0))))
            for wall in room.walls:
                msp.add_line(tuple(map(float, wall.p0_2)), tuple(map(float, wall.p1_2)), dxfattribs={'layer': 'WALLS'})
        for o in layout.openings:
            msp.add_line(tuple(map(float, o.p0_2)), tuple(map(float, o.p1_2)),
                         dxfattribs={'layer': OPENING_LAYERS[o.kind]})
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue()


def to_nav2_vector_objects(polygons: list[np.ndarray], frame_id: str = 'map', resolution_m: float = 0.05) -> str:
    """A params file for Nav2's vector_object_server (Lyrical, Rolling: Nav2 1.5+) and the
    costmap_filter_info_server beside it: each room one closed polygon of free cells (value 0) in a
    map of occupied cells (default_value 100), the mask a KeepoutFilter keeps the robot inside by."""
    import yaml
    rooms = {f'room_{i}': {'type': 'polygon', 'frame_id': frame_id, 'closed': True, 'value': 0,
                           'points': [round(float(v), 4) for v in _check(p).reshape(-1)]}
             for i, p in enumerate(polygons)}
    doc = {'vector_object_server': {'ros__parameters': {
        'map_topic': 'vo_map', 'global_frame_id': frame_id, 'resolution': float(resolution_m), 'default_value': 100,
        'overlay_type': 0, 'update_frequency': 1.0, 'transform_tolerance': 0.1, 'shapes': list(rooms), **rooms}},
        'costmap_filter_info_server': {'ros__parameters': {
            'type': 0, 'filter_info_topic': 'costmap_filter_info', 'mask_topic': 'vo_map', 'base': 0.0,
            'multiplier': 1.0}}}
    return ('# Nav2 1.5+ (Lyrical, Rolling): `ros2 launch nav2_map_server vector_object_server.launch.py '
            'params_file:=THIS`; a KeepoutFilter on /costmap_filter_info keeps the robot in the room(s).\n'
            + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


def export(polygon_n2: np.ndarray, fmt: str, properties: dict | None = None, layout: 'RoomLayout | None' = None) -> str:
    """The perimeter (and the rooms and openings of `layout`, where given) in format `fmt`."""
    if fmt == 'geojson':
        return to_geojson(polygon_n2, properties, layout)
    if fmt == 'svg':
        return to_svg(polygon_n2, layout)
    if fmt == 'dxf':
        return to_dxf(polygon_n2, layout)
    if fmt == 'ifc':
        from .ifc import to_ifc
        return to_ifc(polygon_n2, layout, name=str((properties or {}).get('name', 'perimeter scan')))
    if fmt == 'nav2-vo':
        rooms = [r.polygon_n2 for r in layout.rooms] if layout is not None and layout.rooms else [polygon_n2]
        return to_nav2_vector_objects(rooms, (properties or {}).get('frame_id', 'map'))
    raise InputError(f"unknown export format '{fmt}': use one of {', '.join(FORMATS)}")
