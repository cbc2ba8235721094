"""`perimeter synth OUT`: render a synthetic posed room (or an apartment or house) into a contract
bag plus `<name>.gt.json` (a floor's with its rooms, doors, windows and passages)."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from ..core.synthetic.recording import ROBOT_LAYOUTS
    from ..core.synthetic.sequence import SCENE_KINDS
    from ..core.synthetic.trajectory import PATH_KINDS
    p = sub.add_parser('synth', help='render a synthetic posed room into a bag',
                       description='Renders RGB, depth and labels of a synthetic room along a scanning camera path '
                                   'with Open3D raycasting, and writes them on the contract topics.')
    p.add_argument('out', type=Path, help='bag path: NAME.mcap (bare MCAP) or a directory (rosbag2)')
    p.add_argument('--kind', choices=SCENE_KINDS, default=None,
                   help='room shape, or apartment (4-8 rooms) or house (10-17 rooms, a garage, an open plan), '
                        'walked through by a tour of every room; default: a random room')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--frames', type=int, default=None,
                   help='frames (default 240; an apartment or house: as long as its tour takes at --rate)')
    p.add_argument('--width', type=int, default=320)
    p.add_argument('--height', type=int, default=240)
    p.add_argument('--rate', type=float, default=15.0, help='frame rate (Hz)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--compressed', action='store_true', help='JPEG images on /camera/image_raw/compressed')
    p.add_argument('--jpeg-quality', type=int, default=90)
    p.add_argument('--depth', choices=('32FC1', '16UC1', 'compressedDepth', 'compressedDepth32', 'native', 'none'),
                   default=None, help='depth encoding: 32FC1 m, 16UC1 mm, compressedDepth (16UC1 PNG), '
                                      "compressedDepth32 (inverse-depth PNG), the --layout driver's native one, none "
                                      '(default: 32FC1, or native with --layout)')
    p.add_argument('--layout', choices=('contract',) + tuple(ROBOT_LAYOUTS), default='contract',
                   help="topic names and frames: the graph's contract topics, or those of a camera driver "
                        '(with the pose on TF or another --pose-source)')
    p.add_argument('--pose-source', choices=('tf', 'odometry', 'pose_cov'), default='tf',
                   help='with --layout: tf (map -> odom -> base_link -> camera link -> optical frame), odometry '
                        '(nav_msgs/Odometry of base_link on /odom) or pose_cov (PoseWithCovarianceStamped)')
    p.add_argument('--tf-rate', type=float, default=50.0, help='with --layout: rate of odometry / TF (Hz)')
    p.add_argument('--no-clutter', action='store_true', help='no furniture')
    p.add_argument('--path', choices=PATH_KINDS, default=None,
                   help='camera path: walk, robot, fast (1.5-2 m/s with snap head turns) or spin (one spot, turning '
                        'while nodding: no translation); default: random walk or robot')
    p.add_argument('--drop-frames', type=float, default=0.0, metavar='FRACTION',
                   help='the stream loses this fraction of the frames, in bursts of 1-4 (0-0.5)')
    p.add_argument('--relocalise', type=float, nargs=3, default=None, metavar=('DX_M', 'DY_M', 'YAW_DEG'),
                   help='the poses of the first half are given in a map frame off by this, the rest in the true '
                        'frame (a localiser correcting its map half-way)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..core.errors import ConfigError
    from ..core.synthetic.recording import write_robot_bag, write_sequence_bag
    from ..core.synthetic.sequence import FLOOR_KINDS, SynthConfig, generate
    n_frames = args.frames if args.frames is not None or args.kind in FLOOR_KINDS else 240
    if (n_frames is not None and n_frames < 1) or args.width < 16 or args.height < 16 or args.rate <= 0:
        raise ConfigError('need --frames >= 1, --width/--height >= 16 and --rate > 0')
    seq = generate(SynthConfig(seed=args.seed, kind=args.kind, n_frames=n_frames, width=args.width,
                               height=args.height, rate_hz=args.rate, clutter=not args.no_clutter,
                               path_kind=args.path, dropped_frames=args.drop_frames,
                               relocalisation=tuple(args.relocalise) if args.relocalise else None))
    with tqdm(total=len(seq), unit='frame', desc='synth') as bar:
        if args.layout == 'contract':
            depth = args.depth or '32FC1'
            if depth not in ('32FC1', '16UC1', 'none'):
                raise ConfigError(f'--depth {depth} needs a driver --layout: contract bags carry 32FC1 or 16UC1')
            gt = write_sequence_bag(seq, args.out, storage=args.storage, compressed=args.compressed,
                                    jpeg_quality=args.jpeg_quality, depth_encoding=None if depth == 'none' else depth,
                                    progress=bar)
        else:
            if args.storage != 'mcap' or not args.out.name.endswith('.mcap'):
                raise ConfigError('driver layouts are written as a bare .mcap file: give OUT as NAME.mcap')
            gt = write_robot_bag(seq, args.out, layout=args.layout, depth=args.depth or 'native',
                                 pose_source=args.pose_source, tf_rate_hz=args.tf_rate, compressed=args.compressed,
                                 progress=bar)
    if seq.apartment is not None:
        print(f'{args.kind} of {len(seq.apartment.rooms)} rooms, {len(seq.apartment.openings)} openings, '
              f'{seq.plan.area_m2:.1f} m2, {len(seq)} frames: {args.out}')
    else:
        print(f'{seq.plan.kind} room, {len(seq.plan.polygon_n2)} corners, {seq.plan.area_m2:.1f} m2: {args.out}')
    print(f'ground truth: {gt}')
    return 0
