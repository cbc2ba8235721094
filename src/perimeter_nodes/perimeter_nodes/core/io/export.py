"""Exports of a perimeter polygon for downstream tools: GeoJSON (web, GIS), SVG (drawing), DXF
(CAD: ASCII R12 with one closed POLYLINE, which every DXF reader takes). Coordinates stay metres in
`map`; SVG flips y so the picture reads like the top-down view."""
from __future__ import annotations

import json

import numpy as np

from ..errors import InputError

FORMATS = ('geojson', 'svg', 'dxf')


def _check(polygon_n2: np.ndarray) -> np.ndarray:
    poly = np.asarray(polygon_n2, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise InputError(f'export needs a polygon of >= 3 finite (x, y) vertices, got shape {poly.shape}')
    return poly


def to_geojson(polygon_n2: np.ndarray, properties: dict | None = None) -> str:
    """A GeoJSON Feature with one Polygon ring (closed, counter-clockwise as RFC 7946 asks)."""
    poly = _check(polygon_n2)
    ring = [[float(x), float(y)] for x, y in poly] + [[float(poly[0, 0]), float(poly[0, 1])]]
    feature = {'type': 'Feature', 'geometry': {'type': 'Polygon', 'coordinates': [ring]},
               'properties': dict(properties or {})}
    return json.dumps({'type': 'FeatureCollection', 'features': [feature]}, indent=1)


def to_svg(polygon_n2: np.ndarray, px_per_m: float = 100.0, margin_m: float = 0.5) -> str:
    """An SVG drawing of the polygon; 1 m = `px_per_m` user units, y up in the picture."""
    poly = _check(polygon_n2)
    lo, hi = poly.min(axis=0) - margin_m, poly.max(axis=0) + margin_m
    w, h = (hi - lo) * px_per_m
    pts = ' '.join(f'{(x - lo[0]) * px_per_m:.1f},{(hi[1] - y) * px_per_m:.1f}' for x, y in poly)
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0f}" height="{h:.0f}" '
            f'viewBox="0 0 {w:.1f} {h:.1f}">\n'
            f'  <polygon points="{pts}" fill="#dfe9f5" stroke="#1f4e8c" stroke-width="{0.05 * px_per_m:.1f}"/>\n'
            '</svg>\n')


def to_dxf(polygon_n2: np.ndarray, layer: str = 'PERIMETER') -> str:
    """An ASCII DXF (R12) with the polygon as one closed POLYLINE on `layer`, units metres."""
    poly = _check(polygon_n2)
    out = ['0', 'SECTION', '2', 'HEADER', '9', '$INSUNITS', '70', '6', '0', 'ENDSEC',
           '0', 'SECTION', '2', 'ENTITIES', '0', 'POLYLINE', '8', layer, '66', '1', '70', '1']
    for x, y in poly:
        out += ['0', 'VERTEX', '8', layer, '10', f'{x:.6f}', '20', f'{y:.6f}', '30', '0.0']
    out += ['0', 'SEQEND', '0', 'ENDSEC', '0', 'EOF']
    return '\n'.join(out) + '\n'


def export(polygon_n2: np.ndarray, fmt: str, properties: dict | None = None) -> str:
    if fmt == 'geojson':
        return to_geojson(polygon_n2, properties)
    if fmt == 'svg':
        return to_svg(polygon_n2)
    if fmt == 'dxf':
        return to_dxf(polygon_n2)
    raise InputError(f"unknown export format '{fmt}': use one of {', '.join(FORMATS)}")
