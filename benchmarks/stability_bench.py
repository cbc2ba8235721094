"""Stability of the published perimeter once the room is fully seen, with and without held walls.

For each room kind and seed: `perimeter synth` a bag, `perimeter replay` it (single process) with
`hold_walls` on and off, read every /perimeter/polygon of output.mcap, and from the first polygon
within IoU `--seen-iou` (0.98) of the ground truth ("the room is fully seen") on, report how often the polygon was
republished, the IoU between successive polygons (mean, min) and the largest corner move; and,
over the whole run, how much the corners that have settled (within 0.1 m of their final place)
still move between successive polygons (the summed moves per final corner, mm): the jitter of
walls already well observed while the rest of the room comes into view.

`--offline` runs the same stages without DDS, deterministically: geometric labels, TSDF fusion,
an estimate every `--every` frames (1 s at 15 Hz), tracked with holding on and off, and the
estimator's republish rule (a corner moved more than 0.02 m).

    python benchmarks/stability_bench.py [--kinds L U] [--seeds 5001] [--frames 600] [--offline] [--workdir DIR]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from perimeter_nodes.core.evaluation.metrics import polygon_iou
from perimeter_nodes.core.io import messages
from perimeter_nodes.core.io.bag import BagReader
from perimeter_nodes.core.io.report import read_polygon_json
from perimeter_nodes.launch.params import load_params, write_params


def perimeter(*args: str) -> None:
    r = subprocess.run([sys.executable, '-m', 'perimeter_nodes.cli', *args], capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f'perimeter {" ".join(args)} failed:\n{r.stdout}\n{r.stderr}')


def polygons(mcap: Path) -> list[np.ndarray]:
    out = []
    for msg in BagReader(mcap).messages(['/perimeter/polygon']):
        poly = messages.msg_to_polygon(messages.deserialize(msg.raw, msg.msgtype))
        if len(poly) >= 3:
            out.append(poly)
    return out


def corner_move_m(a_n2: np.ndarray, b_n2: np.ndarray) -> float:
    d = np.linalg.norm(a_n2[:, None] - b_n2[None], axis=2)
    return float(max(d.min(axis=0).max(), d.min(axis=1).max()))


def offline_polygons(bag: Path, hold: bool, every: int, tolerance_m: float = 0.02) -> list[np.ndarray]:
    """The polygons the estimator would publish for the bag's frames, estimated every `every` frames."""
    from perimeter_nodes.core.errors import InputError
    from perimeter_nodes.core.io.contract import read_frames
    from perimeter_nodes.core.perimeter.tracking import HoldConfig, track
    from perimeter_nodes.core.pipeline import Pipeline

    pipeline, tracked, published = Pipeline(), None, []
    for i, f in enumerate(read_frames(bag)):
        pipeline.add(f)
        if (i + 1) % every:
            continue
        points = pipeline.fusion.wall_points()
        try:
            tracked = track(tracked, pipeline.estimate(), points[:, :2], f.stamp_ns, HoldConfig(enabled=hold))
        except InputError:
            continue
        if not published or len(published[-1]) != len(tracked.polygon_n2) or \
                corner_move_m(published[-1], tracked.polygon_n2) > tolerance_m:
            published.append(tracked.polygon_n2)
    return published


def settled_corner_motion_mm(polys: list[np.ndarray], near_m: float = 0.1) -> float:
    """Mean over the final polygon's corners of the summed moves of their nearest vertex between
    successive polygons in which it is within near_m of the final corner (mm)."""
    totals = []
    for corner_2 in polys[-1]:
        nearest = [p[np.argmin(np.linalg.norm(p - corner_2, axis=1))] for p in polys]
        total = sum(float(np.linalg.norm(b - a)) for a, b in zip(nearest, nearest[1:])
                    if np.linalg.norm(a - corner_2) <= near_m and np.linalg.norm(b - corner_2) <= near_m)
        totals.append(total)
    return 1e3 * float(np.mean(totals))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--kinds', nargs='+', default=['L', 'U'])
    ap.add_argument('--seeds', nargs='+', type=int, default=[5001])
    ap.add_argument('--frames', type=int, default=240)
    ap.add_argument('--workdir', type=Path, default=None)
    ap.add_argument('--offline', action='store_true', help='core stages without DDS (deterministic)')
    ap.add_argument('--seen-iou', type=float, default=0.98, help='IoU to the ground truth that counts as seen')
    ap.add_argument('--every', type=int, default=15, help='--offline: frames between estimates')
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix='stability_bench_'))
    work.mkdir(parents=True, exist_ok=True)
    print('| room | hold_walls | polygons | after seen | successive IoU mean | min | largest corner move (m) '
          '| settled corner motion (mm) | final IoU |')
    print('|---|---|---|---|---|---|---|---|---|')
    for kind in args.kinds:
        for seed in args.seeds:
            bag = work / f'{kind}_{seed}.mcap'
            if not bag.exists():
                perimeter('synth', str(bag), '--kind', kind, '--seed', str(seed), '--frames', str(args.frames),
                          '--depth', '16UC1')
            gt = read_polygon_json(work / f'{kind}_{seed}.gt.json')
            for hold in (True, False):
                if args.offline:
                    polys = offline_polygons(bag, hold, args.every)
                else:
                    out = work / f'{kind}_{seed}_hold{int(hold)}'
                    out.mkdir(exist_ok=True)
                    params = write_params(load_params(), out / 'bench_params.yaml',
                                          overrides={'perimeter_estimator': {'hold_walls': hold}})
                    perimeter('replay', str(bag), '--out', str(out), '--single-process', '--no-progress', '--force',
                              '--params', str(params))
                    polys = polygons(out / 'output.mcap')
                seen = next((i for i, p in enumerate(polys) if polygon_iou(p, gt) >= args.seen_iou), None)
                if seen is None:
                    final = polygon_iou(polys[-1], gt) if polys else 0.0
                    print(f'| {kind} {seed} | {hold} | {len(polys)} | never seen (IoU >= {args.seen_iou}) '
                          f'| | | | | {final:.3f} |')
                    continue
                after = polys[seen:]
                ious = [polygon_iou(a, b) for a, b in zip(after, after[1:])] or [1.0]
                moves = [corner_move_m(a, b) for a, b in zip(after, after[1:]) if len(a) and len(b)] or [0.0]
                print(f'| {kind} {seed} | {hold} | {len(polys)} | {len(after)} | {statistics.mean(ious):.4f} | '
                      f'{min(ious):.4f} | {max(moves):.3f} | {settled_corner_motion_mm(polys):.0f} | '
                      f'{polygon_iou(polys[-1], gt):.3f} |', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
