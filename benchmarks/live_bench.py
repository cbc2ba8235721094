"""Live speed of the node graph: a synthetic RGB-D (or RGB-only) room streamed at a fixed rate
into `perimeter launch` (one process per node, default best-effort camera QoS), as a camera would.

Does the graph keep up (frames in against frames fused over time, the lag of the newest fused
frame behind the newest published one, which grows without bound when a backlog builds), how far
the polygon trails the newest frame (for every wall cloud the estimator answers: its arrival time
minus the publication time of the newest frame fused into that cloud), and the per-stage medians
each node reports in /diagnostics. Prints a table and writes JSON.

    python benchmarks/live_bench.py [--seconds 40] [--rate 15] [--width 320 --height 240] [--no-depth]
                                    [--json out.json] [--workdir DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))

from perimeter_nodes.core.evaluation.metrics import polygon_iou  # noqa: E402
from perimeter_nodes.harness.live import LaunchedGraph, LiveSession, synthetic_bag  # noqa: E402
from perimeter_nodes.harness.player import stream_bag  # noqa: E402
from perimeter_nodes.core.io.camera_stream import open_camera  # noqa: E402
from perimeter_nodes.launch.supervisor import NODES  # noqa: E402


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float('nan')


def _thirds(values: list[float]) -> tuple[float, float]:
    """Medians of the first and the last third (a growing backlog shows as last >> first)."""
    k = max(1, len(values) // 3)
    return (_pct(values[:k], 50), _pct(values[-k:], 50)) if values else (float('nan'), float('nan'))


def run(args: argparse.Namespace) -> dict:
    work = args.workdir or Path(tempfile.mkdtemp(prefix='live_bench_'))
    work.mkdir(parents=True, exist_ok=True)
    bag, gt = synthetic_bag(work, args.kind, args.seed, args.frames, args.width, args.height)
    camera = open_camera(bag, use_depth=not args.no_depth)
    topics = camera.topics
    load_before = os.getloadavg()
    with LaunchedGraph(log_path=work / 'launch.log') as graph, LiveSession(topics) as live:
        live.wait_for_graph(graph=graph)
        player = live.player
        samples = []  # (t_s, published, fused, acked, lag of the newest fused frame in s, 1-min load average)
        streamer = threading.Thread(target=stream_bag, args=(player, camera, args.rate),
                                    kwargs={'seconds': args.seconds}, daemon=True)
        t0 = time.monotonic()
        streamer.start()
        while streamer.is_alive():
            time.sleep(1.0)
            events = list(player.outputs.frame_events)
            fused = [s for _, n, st, s in events if n == 'tsdf_fuser' and st == 'fused']
            acked = sum(1 for _, n, _, _ in events if n != 'perimeter_estimator')
            newest = max(fused) if fused else None
            now = time.monotonic()
            published_at = player.publication_times()
            lag = now - published_at[newest] if newest in published_at else float('nan')
            samples.append((now - t0, player.frames_published, len(fused), acked, lag, os.getloadavg()[0]))
        time.sleep(3.0)  # the last frames through the graph
        stream_s = samples[-1][0] if samples else float('nan')
        events = list(player.outputs.frame_events)
        published_at = player.publication_times()
        fused_lag = [t - published_at[s] for t, n, st, s in events
                     if n == 'tsdf_fuser' and st == 'fused' and s in published_at]
        polygon_latency = [t - published_at[s] for t, n, st, s in events
                           if n == 'perimeter_estimator' and st in ('published', 'unchanged') and s in published_at]
        counts = dict(player.outputs.ack_counts)
        diagnostics = dict(player.outputs.diagnostics)
        polygon = live.latest_polygon()
        rss = graph.rss_mb()
        restarts = graph.restarts()
        frames_in = player.frames_published
    load_after = os.getloadavg()
    fused_n = counts.get(('tsdf_fuser', 'fused'), 0)
    stages = {n: {k[:-len('_ms_median')]: float(v) for k, v in diagnostics.get(n, {}).items()
                  if k.endswith('_ms_median')} for n in NODES}
    node_counts = {n: {k[len('count_'):]: int(v) for k, v in diagnostics.get(n, {}).items() if k.startswith('count_')}
                   for n in NODES}
    lag_first, lag_last = _thirds([s[4] for s in samples if np.isfinite(s[4])])
    fl_first, fl_last = _thirds(fused_lag)
    return {
        'input': 'RGB-only (multi-view stereo)' if args.no_depth else 'RGB-D (sensor depth)',
        'resolution': f'{args.width}x{args.height}', 'rate_hz': args.rate, 'stream_s': stream_s,
        'room': f'{args.kind} seed {args.seed}, {args.frames} frames per pass, back and forth',
        'load_average_before': load_before, 'load_average_after': load_after, 'cpus': os.cpu_count(),
        'load_average_during_median': _pct([s[5] for s in samples], 50),
        'frames_in': frames_in, 'frames_fused': fused_n, 'acks': {f'{n}:{s}': c for (n, s), c in counts.items()},
        'input_hz': frames_in / stream_s, 'fused_hz': fused_n / stream_s,
        'newest_fused_lag_s_first_third': lag_first, 'newest_fused_lag_s_last_third': lag_last,
        'frame_done_lag_s_median': _pct(fused_lag, 50), 'frame_done_lag_s_p90': _pct(fused_lag, 90),
        'frame_done_lag_s_first_third': fl_first, 'frame_done_lag_s_last_third': fl_last,
        'polygon_latency_s_median': _pct(polygon_latency, 50), 'polygon_latency_s_p90': _pct(polygon_latency, 90),
        'polygon_answers': len(polygon_latency),
        'final_iou': float('nan') if polygon is None else polygon_iou(polygon, gt),
        'stage_ms_median': stages, 'node_counts': node_counts, 'rss_mb_end': rss, 'restarts': restarts,
        'timeline': [dict(zip(('t_s', 'frames_in', 'frames_fused', 'acks', 'newest_fused_lag_s', 'load_1m'), s))
                     for s in samples],
    }


def print_report(r: dict) -> None:
    la, lb = r['load_average_before'], r['load_average_after']
    print(f"\n{r['input']}, {r['resolution']} at {r['rate_hz']:.0f} Hz for {r['stream_s']:.0f} s ({r['room']}); "
          f"load average {la[0]:.1f} before, {r['load_average_during_median']:.1f} during (median), {lb[0]:.1f} after, "
          f"on {r['cpus']} CPUs\n")
    print('| measure | value |')
    print('|---|---|')
    rows = [
        ('frames in / fused', f"{r['frames_in']} / {r['frames_fused']} ({r['input_hz']:.1f} Hz in, "
                              f"{r['fused_hz']:.1f} Hz fused)"),
        ('newest fused frame behind the newest published (median, first / last third)',
         f"{r['newest_fused_lag_s_first_third']:.2f} s / {r['newest_fused_lag_s_last_third']:.2f} s"),
        ('frame_done lag of fused frames (median / p90)',
         f"{r['frame_done_lag_s_median']:.2f} s / {r['frame_done_lag_s_p90']:.2f} s"),
        ('polygon latency behind the newest fused frame (median / p90)',
         f"{r['polygon_latency_s_median']:.2f} s / {r['polygon_latency_s_p90']:.2f} s ({r['polygon_answers']} clouds)"),
        ('final IoU', f"{r['final_iou']:.3f}"),
        ('node restarts', str(r['restarts'])),
    ]
    for k, v in rows:
        print(f'| {k} | {v} |')
    print('\n| node | stage medians (ms) | counts | RSS (MiB) |')
    print('|---|---|---|---|')
    for n in NODES:
        stages = ', '.join(f'{k} {v:.1f}' for k, v in r['stage_ms_median'][n].items())
        counts = ', '.join(f'{k} {v}' for k, v in r['node_counts'][n].items())
        print(f"| {n} | {stages} | {counts} | {r['rss_mb_end'].get(n, float('nan')):.0f} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=40.0, help='how long to stream')
    ap.add_argument('--rate', type=float, default=15.0, help='frames per second')
    ap.add_argument('--width', type=int, default=320)
    ap.add_argument('--height', type=int, default=240)
    ap.add_argument('--frames', type=int, default=240, help='frames of one pass over the room')
    ap.add_argument('--kind', default='L')
    ap.add_argument('--seed', type=int, default=5001)
    ap.add_argument('--no-depth', action='store_true', help='RGB-only: mvs_depth runs multi-view stereo')
    ap.add_argument('--json', type=Path, default=None, help='write the result here')
    ap.add_argument('--workdir', type=Path, default=None)
    args = ap.parse_args()
    result = run(args)
    print_report(result)
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
        print(f'\n{args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
