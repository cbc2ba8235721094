"""Cost of the fused map as state: per-frame fusion with the keyframe store, a full rebuild (what a
pose jump or a load costs), save and load, and the store's memory, on a synthetic scan.

    python benchmarks/map_store_bench.py [--frames 400] [--width 320 --height 256] [--runs 5] [--max-keyframes N]

With --max-keyframes N (a store smaller than the scan needs) it also reports the wall points of
the live map, after a rebuild and after a save/load round trip, and the process's peak memory.
"""
from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from pathlib import Path

from perimeter_nodes.core.fusion.map_store import KeyframeStoreConfig, WallMap
from perimeter_nodes.core.synthetic.recording import sequence_frames
from perimeter_nodes.core.synthetic.sequence import generate_sequence
from perimeter_nodes.core.types import LABEL_WALL


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--frames', type=int, default=400)
    ap.add_argument('--width', type=int, default=320)
    ap.add_argument('--height', type=int, default=256)
    ap.add_argument('--runs', type=int, default=5)
    ap.add_argument('--kind', default='L')
    ap.add_argument('--max-keyframes', type=int, default=100000)
    args = ap.parse_args()
    seq = generate_sequence(seed=7, kind=args.kind, n_frames=args.frames, width=args.width, height=args.height,
                            rate_hz=15.0)
    frames = list(sequence_frames(seq))
    wall_map = WallMap(store_config=KeyframeStoreConfig(max_keyframes=args.max_keyframes))
    fuse_ms = []
    for f in frames:
        start = time.perf_counter()
        wall_map.integrate(f.stamp_ns, f.depth_hw, f.intrinsics, f.world_T_cam, f.labels_hw == LABEL_WALL)
        fuse_ms.append(1e3 * (time.perf_counter() - start))
    store = wall_map.store
    print(f'{len(frames)} frames {args.width}x{args.height} ({args.kind} room, 15 Hz scan): {len(store)} keyframes '
          f'kept ({store.replaced} replaced by a nearby pose), {store.nbytes / 1e6:.1f} MB compressed depth, '
          f'{store.nbytes / max(1, len(store)) / 1e3:.1f} kB per keyframe')
    print(f'fusion + store per frame: median {statistics.median(fuse_ms):.1f} ms')
    path = Path(tempfile.mkdtemp(prefix='map_store_bench_')) / 'tsdf_fuser.npz'
    if args.max_keyframes < 100000:
        live = len(wall_map.wall_points())
        wall_map.rebuild()
        rebuilt = len(wall_map.wall_points())
        wall_map.save(path)
        loaded = WallMap(store_config=wall_map.store.config)
        loaded.load(path)
        print(f'max_keyframes {args.max_keyframes}: {store.evicted} keyframes dropped, {wall_map.rebuilds} rebuilds to '
              f'bound the TSDF, {len(wall_map.retired.points_n3)} retired wall points; wall points live {live}, after '
              f'a rebuild {rebuilt}, after save and load {len(loaded.wall_points())}; peak RSS '
              f'{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB')
    times = {'rebuild': [], 'save': [], 'load (rebuild included)': []}
    for _ in range(args.runs):
        for name, call in (('rebuild', wall_map.rebuild), ('save', lambda: wall_map.save(path)),
                           ('load (rebuild included)', lambda: WallMap().load(path))):
            start = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - start)
    for name, values in times.items():
        print(f'{name}: median {statistics.median(values) * 1e3:.0f} ms over {args.runs} runs '
              f'({statistics.median(values) * 1e3 / max(1, len(store)):.1f} ms per keyframe)')
    print(f'state file: {path.stat().st_size / 1e6:.1f} MB')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
