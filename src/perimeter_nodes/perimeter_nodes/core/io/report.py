"""perimeter.json (the stage's output schema), ground-truth polygon files and top-down plots.

perimeter.json: {"frame_id": "map", "stamp_ns": int, "polygon": [[x, y], ...] (ccw, metres,
first vertex not repeated), "area_m2": float, "perimeter_m": float, "frames_in": int,
"keyframes_used": int, "timings_ms": {stage: median ms}[, "timings_ms_by_node": {node: {stage: median
ms}}], "walls": [{"n_points", "observed_length_m",
"measured"[, "last_update_ns"]}, ...] (edge i = vertex i -> i+1)[, "corners": [{"n_points", "measured",
"last_update_ns"}, ...] (corner i = vertex i)][, "wall_height_m", "rooms": [{"id", "polygon", "area_m2",
"walls": [{"p0", "p1", "room", "thickness_m"}, ...]}, ...], "openings": [{"kind", "p0", "p1", "bottom_m",
"top_m", "width_m", "rooms"}, ...]] (core/rooms/layout.py). The corner and wall-stamp keys come with a tracked perimeter
(the estimator's, core/perimeter/tracking.py): last_update_ns is the stamp of the wall-point cloud
whose fit last placed the wall (of the later of a corner's two walls). Ground truth: {"frame_id":
"map", "polygon": [...], "height": h}.
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..perimeter.tracking import TrackedPerimeter
from ..rooms.layout import RoomLayout
from ..state import write_atomically
from ..types import PerimeterEstimate


def perimeter_json(perimeter: PerimeterEstimate | TrackedPerimeter, *, stamp_ns: int, frames_in: int,
                   keyframes_used: int, timings_ms: dict, frame_id: str = 'map',
                   timings_ms_by_node: dict | None = None, layout: RoomLayout | None = None) -> dict:
    """The perimeter.json document of an estimate, or of a tracked perimeter with the stamps of its
    walls and its corners' support (timings_ms: stage -> median milliseconds; timings_ms_by_node,
    when given: node -> stage -> median milliseconds), with the rooms and openings of `layout`."""
    estimate = perimeter.estimate() if isinstance(perimeter, TrackedPerimeter) else perimeter
    doc = {
        'frame_id': frame_id,
        'stamp_ns': int(stamp_ns),
        'polygon': [[float(x), float(y)] for x, y in np.asarray(estimate.polygon_n2)],
        'area_m2': estimate.area_m2,
        'perimeter_m': estimate.perimeter_m,
        'frames_in': int(frames_in),
        'keyframes_used': int(keyframes_used),
        'timings_ms': {str(k): float(v) for k, v in timings_ms.items()},
        'closed': bool(estimate.closed),
        'walls': [{'n_points': int(w.n_points), 'observed_length_m': float(w.observed_length_m),
                   'measured': bool(w.measured), 'open': bool(w.open)} for w in estimate.walls],
    }
    if timings_ms_by_node is not None:
        doc['timings_ms_by_node'] = {str(n): {str(k): float(v) for k, v in t.items()}
                                     for n, t in timings_ms_by_node.items()}
    if isinstance(perimeter, TrackedPerimeter):
        for wall, tracked in zip(doc['walls'], perimeter.walls):
            wall['last_update_ns'] = int(tracked.last_update_ns)
        doc['corners'] = [{'n_points': int(c.n_points), 'measured': bool(c.measured),
                           'last_update_ns': int(c.last_update_ns)} for c in perimeter.corners]
    if layout is not None:
        doc.update(layout.to_json())
    return doc


def write_perimeter_json(path: str | Path, perimeter: PerimeterEstimate | TrackedPerimeter, *, stamp_ns: int,
                         frames_in: int, keyframes_used: int, timings_ms: dict, frame_id: str = 'map',
                         timings_ms_by_node: dict | None = None, layout: RoomLayout | None = None) -> dict:
    """Write perimeter.json to `path` (parents created) and return the document."""
    doc = perimeter_json(perimeter, stamp_ns=stamp_ns, frames_in=frames_in, keyframes_used=keyframes_used,
                         timings_ms=timings_ms, frame_id=frame_id, timings_ms_by_node=timings_ms_by_node,
                         layout=layout)
    write_atomically(path, json.dumps(doc, indent=2) + '\n')
    return doc


def read_polygon_json(path: str | Path) -> np.ndarray:
    """The (n, 2) float64 polygon (metres) of a perimeter.json or a ground-truth json file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f'{path}: no such file (give a perimeter.json or ground-truth json)') from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f'{path}: not readable JSON ({err}); give a perimeter.json or ground-truth json') from err
    if not isinstance(doc, dict) or 'polygon' not in doc:
        raise InputError(f'{path}: no "polygon" key; expected {{"frame_id": "map", "polygon": [[x, y], ...], ...}}')
    if doc.get('frame_id', 'map') != 'map':
        raise InputError(f'{path}: polygon is in frame {doc["frame_id"]!r}; only "map" polygons can be compared')
    try:
        polygon_n2 = np.asarray(doc['polygon'], dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f'{path}: "polygon" is not a list of [x, y] numbers ({err})') from err
    if polygon_n2.ndim != 2 or polygon_n2.shape[1] != 2 or len(polygon_n2) < 3 or not np.isfinite(polygon_n2).all():
        raise InputError(f'{path}: "polygon" must hold >= 3 finite [x, y] vertices, got shape {polygon_n2.shape}')
    return polygon_n2


def read_layout_json(path: str | Path) -> RoomLayout | None:
    """The rooms and openings of a perimeter.json, or None where it has none."""
    path = Path(path)
    doc = json.loads(path.read_text())
    if 'rooms' not in doc:
        return None
    try:
        return RoomLayout.from_json(doc)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f'{path}: "rooms" or "openings" is malformed ({err!r}); expected the layout that '
                         '`perimeter from-cloud` writes') from err


def _closed(polygon_n2: np.ndarray) -> np.ndarray:
    return np.vstack([polygon_n2, polygon_n2[:1]])


def plot_topdown(path_png: str | Path, *, wall_points_n3: np.ndarray | None = None,
                 polygon_n2: np.ndarray | None = None, camera_xyz_n3: np.ndarray | None = None,
                 gt_polygon_n2: np.ndarray | None = None, title: str = '', layout: RoomLayout | None = None) -> None:
    """Top-down PNG of `map` (x right, y up, metres, 1 m grid, equal aspect): wall points,
    predicted polygon, ground-truth polygon, camera path, rooms and openings, whichever are given."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MultipleLocator

    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    try:
        if wall_points_n3 is not None and len(wall_points_n3):
            pts = np.asarray(wall_points_n3)
            step = max(1, len(pts) // 20000)
            ax.scatter(pts[::step, 0], pts[::step, 1], s=0.5, c='0.55', label='wall points', rasterized=True)
        if gt_polygon_n2 is not None:
            ring = _closed(np.asarray(gt_polygon_n2))
            ax.plot(ring[:, 0], ring[:, 1], '--', c='tab:green', lw=1.5, label='ground truth')
        if polygon_n2 is not None:
            ring = _closed(np.asarray(polygon_n2))
            ax.plot(ring[:, 0], ring[:, 1], '-o', c='tab:red', lw=2, ms=4, label='perimeter')
        if layout is not None:
            for room in layout.rooms:
                ring = _closed(np.asarray(room.polygon_n2))
                ax.fill(ring[:, 0], ring[:, 1], alpha=0.25)
                ax.text(*np.mean(room.polygon_n2, axis=0), str(room.id), ha='center', va='center', fontsize=8)
            colours = {'door': 'tab:orange', 'window': 'tab:cyan', 'opening': 'tab:purple'}
            for o in layout.openings:
                ax.plot([o.p0_2[0], o.p1_2[0]], [o.p0_2[1], o.p1_2[1]], '-', c=colours[o.kind], lw=4, solid_capstyle='butt')
        if camera_xyz_n3 is not None and len(camera_xyz_n3):
            cam = np.asarray(camera_xyz_n3)
            ax.plot(cam[:, 0], cam[:, 1], '-', c='tab:blue', lw=1, label='camera path')
        ax.set_aspect('equal', adjustable='datalim')
        ax.xaxis.set_major_locator(MultipleLocator(1.0))
        ax.yaxis.set_major_locator(MultipleLocator(1.0))
        ax.grid(True, lw=0.4, alpha=0.6)
        ax.set_xlabel('x [m] (map)')
        ax.set_ylabel('y [m] (map)')
        ax.set_title(title)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc='upper right', fontsize=8)
        png = io.BytesIO()
        fig.savefig(png, format='png', bbox_inches='tight')
        write_atomically(path_png, png.getvalue())
    finally:
        plt.close(fig)
