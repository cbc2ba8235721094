"""Rooms, doors and windows of synthetic apartments and houses: from wall clouds (core.rooms through
Pipeline.rooms, the stage `perimeter from-cloud` runs), and from RGB-D scans (Pipeline.fused_rooms,
the stages the graph runs on a replay, in one process).

    python benchmarks/rooms_bench.py [--layout apartment|house] [--split report|tune] [--n 10]
        [--variants dense sparse rough scan rgbd replay] [--frames 900] [--workdir DIR]

Each floor, an apartment (core/synthetic/apartment.py: 4-8 rooms, a corridor, closets, doors,
windows, an open passage, walls 10-20 cm) or with --layout house a house (core/synthetic/house.py:
10-17 rooms of a random partition, a garage, an open plan, halls, laundry, bathrooms, closets), is
sampled as a wall cloud: both faces of interior walls, the inner face of exterior walls, furniture
against the walls hiding them, stray points in the rooms. Variants: dense (400k points, 1 cm
noise, 1% stray), sparse (120k points, 2 cm noise, 3% stray), rough (200k points, 3 cm noise, 6%
stray), scan (dense, and 320k points more on the floor and ceiling: a whole scan); rgbd: the
floor rendered (320x240, sensor depth, 15 Hz) along its tour of every room squeezed into
--frames frames (a minute at 15 Hz for 900), fused frame by frame, the rooms of the fused walls;
replay: the same scan written as a bag by `perimeter synth --kind LAYOUT` and
replayed through the node graph by `perimeter replay` (seeds from the split's first + 10; a bag
already in --workdir is replayed again), the rooms of its perimeter.json. The rooms are split
inside the perimeter of the same walls, as `from-cloud` and the graph split them.
Seeds: `report` (9001, ...) is never used for choosing anything; `tune` (8001, ...) is.
Scores (core/rooms/evaluation.py): each true room's best IoU; a room is found when a one-to-one
match gives it IoU >= 0.5; an opening matches one of its kind within 0.3 m (midpoint) and 0.3 m
(width). Prints markdown tables: per floor, per room kind, per opening kind.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.io.clouds import without_horizontal_surfaces
from perimeter_nodes.core.pipeline import Pipeline
from perimeter_nodes.core.rooms.evaluation import OpeningTruth, score_layout
from perimeter_nodes.core.rooms.layout import RoomLayout
from perimeter_nodes.core.synthetic.apartment import sample_apartment_cloud
from perimeter_nodes.core.synthetic.recording import sequence_frames
from perimeter_nodes.core.synthetic.sequence import FLOOR_KINDS, SynthConfig, generate

SPLIT_SEEDS = {'tune': 8001, 'report': 9001}
VARIANTS = {'dense': dict(n_points=400_000, noise_m=0.01, outlier_fraction=0.01),
            'sparse': dict(n_points=120_000, noise_m=0.02, outlier_fraction=0.03),
            'rough': dict(n_points=200_000, noise_m=0.03, outlier_fraction=0.06),
            'scan': dict(n_points=400_000, noise_m=0.01, outlier_fraction=0.01, levels_fraction=0.8)}


def replay(layout: str, seed: int, frames: int, workdir: Path) -> dict:
    """Synthesise the bag, replay it through the graph, score DIR/perimeter.json against gt.json."""
    bag, out = workdir / f'{layout}_{seed}.mcap', workdir / f'out_{layout}_{seed}'
    steps = [('replay', str(bag), '--out', str(out), '--no-progress', '--force')]
    if not bag.with_name(f'{layout}_{seed}.gt.json').exists():       # a bag of an earlier run is replayed again
        steps.insert(0, ('synth', str(bag), '--kind', layout, '--seed', str(seed), '--frames', str(frames)))
    for args in steps:
        done = subprocess.run([sys.executable, '-m', 'perimeter_nodes.cli', *args], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f'perimeter {args[0]} exited with {done.returncode}:\n{done.stderr[-2000:]}')
    truth = json.loads(bag.with_name(f'{layout}_{seed}.gt.json').read_text())
    found = RoomLayout.from_json(json.loads((out / 'perimeter.json').read_text()))
    metrics = score_layout(found, [np.asarray(r['polygon']) for r in truth['rooms']],
                           [OpeningTruth(o['kind'], np.asarray(o['p0']), np.asarray(o['p1'])) for o in truth['openings']])
    return {'seed': seed, 'variant': 'replay', 'seconds': float('nan'), 'metrics': metrics,
            'names': [r['name'] for r in truth['rooms']]}


def _perimeter_or_none(estimate) -> np.ndarray | None:
    """The polygon of a perimeter estimate (the outline the rooms are split inside), None where the
    walls give none."""
    try:
        return estimate().polygon_n2
    except InputError:
        return None


def run(layout: str, seed: int, variant: str, frames: int) -> dict:
    if variant == 'rgbd':
        sequence = generate(SynthConfig(seed=seed, kind=layout, n_frames=frames))
        apartment, pipeline = sequence.apartment, Pipeline()
        for frame in sequence_frames(sequence):
            pipeline.add(frame)
        outline_n2 = _perimeter_or_none(pipeline.estimate)
        start = time.perf_counter()
        found = pipeline.fused_rooms(outline_n2)
    else:
        apartment = FLOOR_KINDS[layout](np.random.default_rng(seed))
        cloud = sample_apartment_cloud(apartment, np.random.default_rng(seed + 100_000), **VARIANTS[variant])
        points_n3, _ = without_horizontal_surfaces(cloud.points_n3)      # as `perimeter from-cloud` runs it
        pipeline = Pipeline()
        outline_n2 = _perimeter_or_none(lambda: pipeline.perimeter(points_n3))
        start = time.perf_counter()
        found = pipeline.rooms(points_n3, outline_n2=outline_n2)
    seconds = time.perf_counter() - start
    metrics = score_layout(found, [r.polygon_n2 for r in apartment.rooms],
                           [OpeningTruth(o.kind, o.p0_2, o.p1_2) for o in apartment.openings])
    return {'seed': seed, 'variant': variant, 'seconds': seconds, 'metrics': metrics,
            'names': [r.name for r in apartment.rooms]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--layout', choices=tuple(FLOOR_KINDS), default='apartment')
    parser.add_argument('--split', choices=tuple(SPLIT_SEEDS), default='report')
    parser.add_argument('--n', type=int, default=10, help='floors per variant')
    parser.add_argument('--variants', nargs='+', choices=(*VARIANTS, 'rgbd', 'replay'), default=list(VARIANTS))
    parser.add_argument('--frames', type=int, default=900, help='frames of an rgbd or replay scan')
    parser.add_argument('--workdir', type=Path, default=None, help='where replay bags go (default: a temporary folder)')
    args = parser.parse_args()
    seeds = [SPLIT_SEEDS[args.split] + i for i in range(args.n)]
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix='rooms_bench_'))
    workdir.mkdir(parents=True, exist_ok=True)
    rows = [replay(args.layout, seed + 10, args.frames, workdir) if variant == 'replay'
            else run(args.layout, seed, variant, args.frames)
            for variant in args.variants for seed in seeds]

    print(f'## {args.layout}s, split {args.split} (seeds {seeds[0]}-{seeds[-1]})\n')
    print('| variant | seed | rooms true / found / returned | mean best IoU | doors P / R | windows P / R | '
          'passages P / R | s |')
    print('|---|---|---|---|---|---|---|---|')
    for r in rows:
        m = r['metrics']
        o = m.openings
        print(f"| {r['variant']} | {r['seed']} | {m.n_true_rooms} / {m.rooms_found} / {m.n_rooms} | "
              f"{m.mean_best_iou:.3f} | " + ' | '.join(f"{o[k]['precision']:.2f} / {o[k]['recall']:.2f}"
                                                        for k in ('door', 'window', 'opening'))
              + f" | {r['seconds']:.1f} |")

    for variant in args.variants:
        mine = [r for r in rows if r['variant'] == variant]
        by_kind = defaultdict(list)
        for r in mine:
            for name, iou in zip(r['names'], r['metrics'].best_iou_per_room):
                by_kind[name].append(iou)
        n_true = sum(r['metrics'].n_true_rooms for r in mine)
        found = sum(r['metrics'].rooms_found for r in mine)
        all_ious = [iou for r in mine for iou in r['metrics'].best_iou_per_room]
        print(f'\n### {variant}: {found}/{n_true} rooms found, mean best IoU {np.mean(all_ious):.3f}, '
              f'every room found in {sum(r["metrics"].rooms_found == r["metrics"].n_true_rooms == r["metrics"].n_rooms for r in mine)}'
              f'/{len(mine)} {args.layout}s' + ('' if variant == 'replay' else
                                                f', median {statistics.median(r["seconds"] for r in mine):.1f} s '
                                                f'a {args.layout} (the room split)') + '\n')
        print('| room kind | rooms | mean best IoU | min |')
        print('|---|---|---|---|')
        for name in sorted(by_kind):
            print(f'| {name} | {len(by_kind[name])} | {np.mean(by_kind[name]):.3f} | {np.min(by_kind[name]):.3f} |')
        print('\n| opening kind | true | returned | precision | recall |')
        print('|---|---|---|---|---|')
        for kind in ('door', 'window', 'opening'):
            n_t = sum(r['metrics'].openings[kind]['n_true'] for r in mine)
            n_p = sum(r['metrics'].openings[kind]['n_pred'] for r in mine)
            tp_r = sum(r['metrics'].openings[kind]['recall'] * r['metrics'].openings[kind]['n_true'] for r in mine)
            tp_p = sum(r['metrics'].openings[kind]['precision'] * r['metrics'].openings[kind]['n_pred'] for r in mine)
            print(f'| {kind} | {n_t} | {n_p} | {tp_p / max(n_p, 1):.3f} | {tp_r / max(n_t, 1):.3f} |')
    print(f'\nload average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
