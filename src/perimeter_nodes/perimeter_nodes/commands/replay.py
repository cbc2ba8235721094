"""`perimeter replay BAG --out DIR`: play a bag through the node graph and summarise the result."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('replay', help='play a rosbag2 through the node graph, record outputs',
                       description='Plays a rosbag2 (directory with metadata.yaml, MCAP or sqlite3, or a bare '
                                   '.mcap) onto the contract topics, runs the node graph, records every '
                                   '/perimeter/* topic into DIR/output.mcap and writes DIR/perimeter.json '
                                   'and DIR/perimeter.png.')
    p.add_argument('bag', type=Path)
    p.add_argument('--out', type=Path, required=True, help='output directory')
    p.add_argument('--rate', type=float, default=0.0,
                   help='1: recorded rate; R: R times faster; 0 (default): as fast as the graph takes it')
    p.add_argument('--no-depth', action='store_true', help="ignore the bag's depth topic (RGB-only run)")
    add_camera_arguments(p)
    p.add_argument('--single-process', action='store_true', help='run the four nodes in this process')
    p.add_argument('--params', type=Path, default=None, help='params file (default: config/perimeter.yaml)')
    p.add_argument('--domain-id', type=int, default=None,
                   help='ROS_DOMAIN_ID to run on, with the discovery settings of the environment (default: a random '
                        'one on localhost only, so that neither other graphs nor a robot network see the replay)')
    p.add_argument('--clusterer', default=None,
                   help='wall clusterer of perimeter_estimator: ransac (= classic) or clusternet '
                        '(default: the params file)')
    p.add_argument('--floor-z', type=float, default=None, metavar='Z',
                   help="the floor's height in the bag's world frame (m; 0 for a robot's map on the floor): RGB-only "
                        'walls from where they meet the floor need it (default: the params file; NaN there: '
                        'measured from stereo depth of the floor)')
    p.add_argument('--force', action='store_true', help='replace the results of an earlier replay into --out')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.set_defaults(func=run)


def add_camera_arguments(p: argparse.ArgumentParser) -> None:
    """--remap and --world-frame: which of a bag's topics and frames are the camera."""
    p.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                   help='play bag topic FROM as the graph\'s input TO (/camera/image_raw, /camera/camera_info, '
                        '/camera/depth/image_raw, /camera/pose, /tf, ...); repeatable. Without it the camera is '
                        'found by what the topics hold (RealSense, ZED, OAK-D, Azure Kinect, Orbbec names work)')
    p.add_argument('--world-frame', default='map',
                   help='the frame the perimeter is in: camera poses from TF are looked up from it (default map)')


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..core.errors import ConfigError
    from ..harness.replay import ReplayOptions, replay
    if args.rate < 0:
        raise ConfigError(f'--rate must be >= 0, got {args.rate}')
    result = replay(ReplayOptions(bag=args.bag, out_dir=args.out, rate=args.rate, use_depth=not args.no_depth,
                                  single_process=args.single_process, params_file=args.params,
                                  domain_id=args.domain_id, clusterer=args.clusterer, floor_z_m=args.floor_z,
                                  remaps=tuple(args.remap), world_frame=args.world_frame,
                                  force=args.force,
                                  progress=not args.no_progress))
    print(f'frames: {result.frames_in} in, {result.frames_fused} fused, {result.frames_dropped} dropped, '
          f'{result.frames_skipped} skipped while the graph was busy, {result.frames_lost} lost; '
          f'{result.skipped_messages} unreadable messages skipped')
    if len(result.latency_s):
        print(f'speed: {result.frames_fused / result.play_s:.1f} frames/s fused; a frame takes '
              f'{np.median(result.latency_s):.2f} s from publication to fusion (median, '
              f'{np.percentile(result.latency_s, 90):.2f} s p90)')
    print(f'recording: {result.mcap_path}')
    if result.polygon_n2 is None:
        print('no polygon: the graph did not see enough of the walls (see the logs in the output folder)')
        print(f'picture: {result.png_path}')
        return 1
    data = json.loads(result.json_path.read_text())
    print(f'polygon ({len(result.polygon_n2)} corners, {data["area_m2"]:.2f} m2, {data["perimeter_m"]:.2f} m):')
    print('  ' + json.dumps([[round(x, 3), round(y, 3)] for x, y in result.polygon_n2]))
    print(f'perimeter: {result.json_path}')
    print(f'picture: {result.png_path}')
    return 0
