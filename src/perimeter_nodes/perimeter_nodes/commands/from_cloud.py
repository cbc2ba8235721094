"""`perimeter from-cloud CLOUD --out DIR [--viewpoints FILE]`: the perimeter, rooms, doors and windows
of a point cloud (.ply, .pcd, .npy, .bin; metres), written to DIR/perimeter.json and
DIR/perimeter.png. A whole scan will do: where a tenth or more of the points lie on horizontal
surfaces (its floor and ceiling), those are left out first (--keep-horizontal keeps them). The
optional viewpoints (camera centres, the same formats and up axis) place walls the cloud misses."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.io.clouds import DEFAULT_MAX_BYTES, read_cloud, without_horizontal_surfaces
from ..core.io.report import plot_topdown, write_perimeter_json
from ..core.perimeter.clustering import available_clusterers
from ..core.perimeter.estimator import PerimeterConfig, wall_band
from ..core.perimeter.walls import ORIENTATION_MODES
from ..core.pipeline import Pipeline, PipelineConfig

_DEFAULTS = PerimeterConfig()
MAX_STOREY_M = 20.0      # a cloud spanning more than this in height is not one storey in metres


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('from-cloud', help='perimeter of a wall point cloud file',
                                   description=__doc__)
    parser.add_argument('cloud', metavar='CLOUD', help='.ply, .pcd, .npy or .bin (float32 x y z [r g b]) file')
    parser.add_argument('--out', required=True, type=Path, help='output folder (created)')
    parser.add_argument('--up', choices=('z', 'y'), default='z', help='up axis of the cloud (default z)')
    parser.add_argument('--clusterer', default=_DEFAULTS.clusterer,
                        help=f'wall clusterer (registered: {", ".join(available_clusterers())})')
    parser.add_argument('--orientation', choices=ORIENTATION_MODES, default=_DEFAULTS.orientation,
                        help='wall angle snapping (default auto: per wall from the evidence)')
    parser.add_argument('--max-bytes', type=int, default=DEFAULT_MAX_BYTES,
                        help='refuse clouds larger than this many bytes (default %(default)s)')
    parser.add_argument('--alpha', type=float, default=_DEFAULTS.alpha_per_m,
                        help='alpha-shape parameter, 1/m (default %(default)s)')
    parser.add_argument('--d-cull', type=float, default=_DEFAULTS.d_cull_m,
                        help='cull points farther than this from the outer contour, m (default %(default)s)')
    parser.add_argument('--n-points', type=int, default=_DEFAULTS.n_points,
                        help='points kept after culling (default %(default)s)')
    parser.add_argument('--z-min', type=float, default=_DEFAULTS.z_min_m,
                        help='wall band bottom above the floor, m (default %(default)s)')
    parser.add_argument('--z-max', type=float, default=_DEFAULTS.z_max_m,
                        help='wall band top above the floor, m (default %(default)s)')
    parser.add_argument('--viewpoints', default=None, metavar='FILE',
                        help='camera centres (a cloud file in the same frame): the room contains them')
    parser.add_argument('--floor-z', type=float, default=None, metavar='Z',
                        help="the floor's height in the cloud's frame, m (default: the cloud's lowest points)")
    parser.add_argument('--scale', type=float, default=1.0,
                        help='multiply the coordinates by this to get metres (0.001 for millimetres)')
    parser.add_argument('--keep-horizontal', action='store_true',
                        help='use every point: do not leave out those on floors, ceilings and table tops')
    parser.add_argument('--no-rooms', action='store_true', help='the outer perimeter only: no rooms and openings')
    parser.add_argument('--seed', type=int, default=0, help='random seed of subsampling and RANSAC')
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not (np.isfinite(args.scale) and args.scale > 0):
        raise InputError(f'--scale {args.scale}: give a positive factor (0.001 turns millimetres into metres)')
    points_n3 = read_cloud(args.cloud, up=args.up, max_bytes=args.max_bytes) * args.scale
    height_m = float(np.percentile(points_n3[:, 2], 99) - np.percentile(points_n3[:, 2], 1))
    if height_m > MAX_STOREY_M:
        raise InputError(f'{args.cloud}: its points span {height_m:.0f} m in height, not one storey in metres: '
                         'pass --scale (0.001 for millimetres, 0.01 for centimetres) or cut the cloud to one floor')
    horizontal_note = ''
    if not args.keep_horizontal:
        points_n3, n_left_out = without_horizontal_surfaces(points_n3)
        horizontal_note = f', {n_left_out} points on floors and ceilings left out' if n_left_out else ''
    config = PerimeterConfig(alpha_per_m=args.alpha, d_cull_m=args.d_cull, n_points=args.n_points,
                             clusterer=args.clusterer, orientation=args.orientation,
                             z_min_m=args.z_min, z_max_m=args.z_max)
    viewpoints_n3 = None
    if args.viewpoints is not None:
        viewpoints_n3 = read_cloud(args.viewpoints, up=args.up, max_bytes=args.max_bytes) * args.scale
    pipeline = Pipeline(PipelineConfig(perimeter=config))
    estimate = pipeline.perimeter(points_n3, viewpoints_n3, np.random.default_rng(args.seed))
    layout, rooms_note = None, ''
    if not args.no_rooms:
        try:
            layout = pipeline.rooms(points_n3, args.floor_z, None if viewpoints_n3 is None else viewpoints_n3[:, :2],
                                    estimate.polygon_n2)
            rooms_note = f', {len(layout.rooms)} rooms, ' + ', '.join(
                f'{sum(o.kind == k for o in layout.openings)} {k}s' for k in ('door', 'window', 'opening'))
        except InputError as err:
            rooms_note = f'; no rooms: {err}'
    timings_ms = {**estimate.timings_ms, **{stage: float(np.median(ms)) for stage, ms in pipeline.timings_ms.items()}}
    args.out.mkdir(parents=True, exist_ok=True)
    write_perimeter_json(args.out / 'perimeter.json', estimate, stamp_ns=Path(args.cloud).stat().st_mtime_ns,
                         frames_in=0, keyframes_used=0, timings_ms=timings_ms, layout=layout)
    plot_topdown(args.out / 'perimeter.png', wall_points_n3=wall_band(points_n3, config.z_min_m, config.z_max_m),
                 polygon_n2=estimate.polygon_n2, title=f'{Path(args.cloud).name}: {estimate.area_m2:.2f} m2',
                 layout=layout)
    n_measured = sum(w.measured for w in estimate.walls)
    print(f'{args.out / "perimeter.json"}: {len(estimate.polygon_n2)} corners, {estimate.area_m2:.2f} m2, '
          f'perimeter {estimate.perimeter_m:.2f} m, {n_measured}/{len(estimate.walls)} walls measured{rooms_note}'
          f'{horizontal_note}')
    return 0
