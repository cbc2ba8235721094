"""`perimeter export perimeter.json --format geojson|svg|dxf|ifc|nav2-vo [--out FILE]`: the perimeter,
and the rooms, doors and windows where perimeter.json has them."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from ..core.io.export import FORMATS
    p = sub.add_parser('export', help="export a perimeter.json (with its rooms and openings) as GeoJSON, SVG, DXF, "
                                      "IFC4 or Nav2's vector objects",
                       description='ifc writes IFC4 (IfcWall, IfcDoor and IfcWindow in their IfcOpeningElement, '
                                   'IfcSpace per room). nav2-vo writes a params file for Nav2 1.5+ '
                                   'vector_object_server (Lyrical, Rolling): each room a closed free polygon of a '
                                   'keepout filter mask.')
    p.add_argument('perimeter_json', type=Path)
    p.add_argument('--format', choices=FORMATS, required=True)
    p.add_argument('--out', type=Path, default=None, help='output file (default: beside the input)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.io.export import export
    from ..core.io.report import read_layout_json, read_polygon_json
    from ..core.state import write_atomically
    polygon = read_polygon_json(args.perimeter_json)
    doc = json.loads(args.perimeter_json.read_text())
    props = {k: doc[k] for k in ('frame_id', 'stamp_ns', 'area_m2', 'perimeter_m') if k in doc}
    out = args.out or args.perimeter_json.with_suffix('.yaml' if args.format == 'nav2-vo' else '.' + args.format)
    layout = read_layout_json(args.perimeter_json)
    write_atomically(out, export(polygon, args.format, props, layout))     # a reader never sees half a file
    print(out)
    return 0
