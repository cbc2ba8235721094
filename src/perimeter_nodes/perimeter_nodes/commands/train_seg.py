"""`perimeter train-seg`: train the wall segmentation PSPNet from scratch, or on from shipped weights
(--init-from), on synthetic rooms + real pseudo-labels, resumably, and export it to models/<name>.pt
with its manifest."""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

_REPO = Path(__file__).resolve().parents[4]
_SHARED_DATA = _REPO.parent / 'shared' / 'data'
_DEFAULT_REAL = (('hololens', _SHARED_DATA / 'hololens_office'), ('7scenes', _SHARED_DATA / '7scenes_redkitchen'))


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split('x'))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f'size {text!r} must look like 320x256') from err
    return w, h


def _capture(text: str) -> tuple[str, str]:
    fmt, sep, folder = text.partition(':')
    if not sep:
        raise argparse.ArgumentTypeError(f'capture {text!r} must look like FORMAT:FOLDER, e.g. 7scenes:/data/kitchen')
    return fmt, folder


def _weights(text: str) -> tuple[float, float, float, float]:
    try:
        weights = tuple(float(v) for v in text.split(','))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f'class weights {text!r} must look like 2,1,1,1') from err
    if len(weights) != 4:
        raise argparse.ArgumentTypeError(f'class weights {text!r}: give four (other, floor, wall, ceiling)')
    return weights


def register(subparsers: argparse._SubParsersAction) -> None:
    from ..core.segmentation.pspnet import PRESETS
    from ..core.segmentation.training import TrainConfig
    p = subparsers.add_parser('train-seg', help='train the wall segmentation network', description=__doc__)
    p.add_argument('--model', choices=sorted(PRESETS), default='pspnet_r18')
    p.add_argument('--run-dir', type=Path, default=Path('runs/seg'), help='caches and resumable checkpoints')
    p.add_argument('--out', type=Path, default=_REPO / 'models', help='where <model>.pt and <model>.json go')
    p.add_argument('--size', type=_size, default=(320, 256), help='rendered/cached frame size WxH')
    p.add_argument('--rooms', type=int, default=150, help='synthetic training rooms')
    p.add_argument('--frames-per-room', type=int, default=20)
    p.add_argument('--real', type=_capture, action='append', default=None, metavar='FORMAT:FOLDER',
                   help='RGB-D capture for pseudo-labels (repeatable; default: the two shared captures if present)')
    p.add_argument('--no-real', action='store_true', help='synthetic frames only')
    p.add_argument('--real-fraction', type=float, default=0.25, help='share of each batch from real frames')
    p.add_argument('--iterations', type=int, default=4000)
    p.add_argument('--batch-size', type=int, default=8)
    p.add_argument('--crop', type=_size, default=(224, 160), help='training crop WxH')
    p.add_argument('--lr', type=float, default=2e-3)
    p.add_argument('--eval-every', type=int, default=500)
    p.add_argument('--threads', type=int, default=1, help='torch CPU threads')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--boundary-weight', type=float, default=TrainConfig.boundary_weight,
                   help='loss weight of the pixels at a boundary between two classes (1: plain cross-entropy)')
    p.add_argument('--class-weights', type=_weights, default=TrainConfig.class_weights, metavar='O,F,W,C',
                   help='loss weight of the pixels of each true class: other, floor, wall, ceiling')
    p.add_argument('--freeze-backbone', action='store_true',
                   help='with --init-from: train the pyramid and the head only, the backbone kept as it is')
    p.add_argument('--layout-weight', type=float, default=TrainConfig.layout_weight,
                   help="loss weight of the layout head (the empty room's floor) beside the classes'")
    p.add_argument('--layout-only', action='store_true',
                   help='with --init-from: train the layout head alone, the classes kept exactly as they are')
    p.add_argument('--distill-weight', type=float, default=TrainConfig.distill_weight, metavar='D',
                   help="with --init-from: the classes' loss is (1-D) x the labels' + D x the distillation "
                        "towards the --init-from network's classes (0: labels only, 1: that network only)")
    p.add_argument('--freeze-batchnorm', action='store_true',
                   help="with --init-from: every batch-norm layer keeps that network's statistics")
    p.add_argument('--init-from', type=Path, default=None, metavar='WEIGHTS',
                   help='start from these weights (e.g. models/pspnet_r18.pt, its manifest beside it) instead of '
                        'random ones')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..core.segmentation.data import AugmentConfig
    from ..core.segmentation.training import TrainConfig, train
    if args.no_real:
        captures = ()
    elif args.real is not None:
        captures = tuple(args.real)
    else:
        captures = tuple((fmt, str(folder)) for fmt, folder in _DEFAULT_REAL if folder.is_dir())
    config = TrainConfig(model=args.model, run_dir=args.run_dir, size_wh=args.size, synthetic_rooms=args.rooms,
                         frames_per_room=args.frames_per_room, real_captures=captures,
                         real_fraction=args.real_fraction if captures else 0.0, iterations=args.iterations,
                         batch_size=args.batch_size, learning_rate=args.lr, eval_every=args.eval_every,
                         threads=args.threads, seed=args.seed, init_from=args.init_from,
                         boundary_weight=args.boundary_weight, class_weights=args.class_weights,
                         freeze_backbone=args.freeze_backbone, layout_weight=args.layout_weight,
                         layout_only=args.layout_only, distill_weight=args.distill_weight,
                         freeze_batchnorm=args.freeze_batchnorm,
                         augment=AugmentConfig(crop_hw=(args.crop[1], args.crop[0])))
    command = 'perimeter train-seg ' + ' '.join(shlex.quote(a) for a in sys.argv[2:])
    result = train(config, lambda **kw: tqdm(mininterval=5.0, **kw), command, args.out)
    for name, scores in result.val_scores.items():
        print(f'{name:<28} wall IoU {scores["wall_iou"]:.3f}  wall F1 {scores["wall_f1"]:.3f}')
    print(f'best iteration {result.best_iteration}; weights: {result.weights_path} ({result.seconds / 60:.1f} min)')
    return 0
