"""End-to-end accuracy of the node graph on synthetic RGB-D (or RGB-only) bags the tests never see.

For each room kind and seed: `perimeter synth` a bag, `perimeter replay` it through the real
DDS graph (one process per node), and score perimeter.json against <name>.gt.json.

    python benchmarks/replay_bench.py [--kinds rectangle L T U] [--seeds 5001 5002] [--no-depth] [--params FILE]
        [--path fast --drop-frames 0.1] [--relocalise 0.8 0.3 20]

--path fast (1.5-2 m/s, snap head turns of several hundred deg/s), --drop-frames and --relocalise
(the first half of the poses in a map frame off by DX DY YAW) are passed to `perimeter synth`.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.io.report import read_polygon_json
from perimeter_nodes.core.synthetic.trajectory import PATH_KINDS


def perimeter(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'perimeter_nodes.cli', *args], capture_output=True, text=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--kinds', nargs='+', default=['rectangle', 'L', 'T', 'U'])
    ap.add_argument('--seeds', nargs='+', type=int, default=[5001, 5002])
    ap.add_argument('--frames', type=int, default=240)
    ap.add_argument('--no-depth', action='store_true', help='RGB-only replay (multi-view stereo depth)')
    ap.add_argument('--single-process', action='store_true')
    ap.add_argument('--params', type=Path, default=None,
                    help='parameters file for the graph (e.g. a copy with mvs_method: network)')
    ap.add_argument('--tag', default='', help='suffix of the output folders (keeps runs with other params apart)')
    ap.add_argument('--workdir', type=Path, default=None)
    ap.add_argument('--path', choices=PATH_KINDS, default=None, help='camera path of the bags')
    ap.add_argument('--drop-frames', type=float, default=0.0)
    ap.add_argument('--relocalise', type=float, nargs=3, default=None, metavar=('DX_M', 'DY_M', 'YAW_DEG'))
    ap.add_argument('--floor-z', type=float, default=None, metavar='Z',
                    help='pass the floor height to the replays (the synthetic floor is at 0)')
    args = ap.parse_args()
    synth_args = ((['--path', args.path] if args.path else []) + ['--drop-frames', str(args.drop_frames)]
                  + (['--relocalise', *map(str, args.relocalise)] if args.relocalise else []))
    bag_tag = (f'_{args.path}' if args.path else '') + (f'_drop{args.drop_frames}' if args.drop_frames else '') \
        + ('_reloc' + '_'.join(map(str, args.relocalise)) if args.relocalise else '')
    work = args.workdir or Path(tempfile.mkdtemp(prefix='replay_bench_'))
    rows = []
    for kind in args.kinds:
        for seed in args.seeds:
            name = f'{kind}_{seed}{bag_tag}'
            bag = work / f'{name}.mcap'
            if not bag.exists():
                r = perimeter('synth', str(bag), '--kind', kind, '--seed', str(seed), '--frames', str(args.frames),
                              *synth_args)
                if r.returncode:
                    print(r.stdout, r.stderr, file=sys.stderr)
                    return 1
            out = work / f'{name}{"_rgb" if args.no_depth else ""}{args.tag}'
            start = time.perf_counter()
            extra = (['--no-depth'] if args.no_depth else []) + (['--single-process'] if args.single_process else []) \
                + (['--params', str(args.params)] if args.params else []) \
                + (['--floor-z', str(args.floor_z)] if args.floor_z is not None else [])
            r = perimeter('replay', str(bag), '--out', str(out), '--no-progress', '--force', *extra)
            wall_s = time.perf_counter() - start
            gt = read_polygon_json(work / f'{name}.gt.json')
            if r.returncode:
                print(f'{kind} {seed}: replay exited with {r.returncode}\n{r.stderr[-1500:]}', file=sys.stderr)
            if not (out / 'perimeter.json').exists():
                rows.append((kind, seed, 0.0, float('nan'), float('nan'), wall_s, 0))
                print(f'{kind} {seed}: no polygon\n{r.stdout[-2000:]}{r.stderr[-2000:]}', file=sys.stderr)
                continue
            pred = json.loads((out / 'perimeter.json').read_text())
            metrics = evaluate_polygon(np.asarray(pred['polygon']), gt)
            rows.append((kind, seed, metrics.iou, metrics.corner_error_m, metrics.spurious_corners, wall_s,
                         pred['frames_in']))
            print(f'{kind:10s} seed {seed}: IoU {metrics.iou:.3f}, corner error {metrics.corner_error_m:.3f} m, '
                  f'{wall_s:.0f} s', file=sys.stderr)
    mode = 'RGB-only (MVS depth)' if args.no_depth else 'RGB-D (sensor depth)'
    params = (f', params {args.params}' if args.params else '') + \
        (f', --floor-z {args.floor_z}' if args.floor_z is not None else '')
    path = f', path {args.path or "random"}, {args.drop_frames:.0%} frames dropped' + \
        (f', relocalised by {args.relocalise}' if args.relocalise else '')
    print(f'\n{mode}, {args.frames} frames per bag, 320x240, seeds {args.seeds}{path}{params}\n')
    print('| room | seed | 2D IoU | corner error (m) | spurious corners | frames | replay wall time (s) |')
    print('|---|---|---|---|---|---|---|')
    for kind, seed, iou, ce, sp, wall_s, n in rows:
        print(f'| {kind} | {seed} | {iou:.3f} | {ce:.3f} | {sp:.2f} | {n} | {wall_s:.0f} |')
    ious = [r[2] for r in rows]
    print(f'| **mean** | | **{statistics.mean(ious):.3f}** | {np.nanmean([r[3] for r in rows]):.3f} | '
          f'{np.nanmean([r[4] for r in rows]):.2f} | | |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
