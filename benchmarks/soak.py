"""Soak: a synthetic room streamed back and forth for a long time through `perimeter launch`, at an
accelerated rate; the resident memory (VmRSS) of every node process and the polygon's IoU against
the ground truth at the start (after the first pass), the middle and the end, plus samples in
between. Prints a table and writes JSON.

    python benchmarks/soak.py [--minutes 60] [--rate 30] [--width 160 --height 120] [--params P] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))

from perimeter_nodes.harness.live import soak, synthetic_bag  # noqa: E402
from perimeter_nodes.launch.supervisor import NODES  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=60.0)
    ap.add_argument('--rate', type=float, default=30.0, help='frames per second (the bag is recorded at 15)')
    ap.add_argument('--width', type=int, default=160)
    ap.add_argument('--height', type=int, default=120)
    ap.add_argument('--frames', type=int, default=150, help='frames of one pass over the room')
    ap.add_argument('--kind', default='L')
    ap.add_argument('--seed', type=int, default=5003)
    ap.add_argument('--samples', type=int, default=12)
    ap.add_argument('--params', type=Path, default=None, help='params file for `perimeter launch`')
    ap.add_argument('--json', type=Path, default=None)
    ap.add_argument('--workdir', type=Path, default=None)
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix='soak_'))
    work.mkdir(parents=True, exist_ok=True)
    bag, gt = synthetic_bag(work, args.kind, args.seed, args.frames, args.width, args.height)
    load_before = os.getloadavg()
    result = soak(bag, gt, 60.0 * args.minutes, args.rate, samples=args.samples, params_file=args.params,
                  log_path=work / 'launch.log',
                  log=lambda m: print(m, flush=True))
    load_after = os.getloadavg()
    print(f'\nsoak: {args.minutes:g} min, {args.kind} room {args.width}x{args.height} at {args.rate:g} Hz; '
          f'{result.frames_published} frames in, {result.frames_fused} fused, {result.restarts} restarts; '
          f'load average {load_before[0]:.1f} before, {load_after[0]:.1f} after\n')
    print('| point | time (min) | frames in | frames fused | IoU | load average | '
          + ' | '.join(f'{n} RSS (MiB)' for n in NODES) + ' |')
    print('|---' * (6 + len(NODES)) + '|')
    for label, fraction in (('start', 0.0), ('middle', 0.5), ('end', 1.0)):
        p = result.at(fraction)
        print(f'| {label} | {p.t_s / 60:.1f} | {p.frames_published:,} | {p.frames_fused:,} | {p.iou:.3f} | '
              f'{p.load_1m:.1f} | ' + ' | '.join(f'{p.rss_mb.get(n, float("nan")):.0f}' for n in NODES) + ' |')
    jumps = result.diagnostics.get('tsdf_fuser', {}).get('count_pose_jumps', '0')
    print(f'\ntsdf_fuser pose jumps counted: {jumps}')
    if args.json is not None:
        args.json.write_text(json.dumps({'minutes': args.minutes, 'rate_hz': args.rate, 'load_before': load_before,
                                         'load_after': load_after, **asdict(result)}, indent=1, default=str))
        print(args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
