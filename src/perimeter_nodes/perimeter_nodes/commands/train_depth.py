"""`perimeter train-depth`: train the MVDepthNet-style depth network on synthetic keyframes (rendered
once into the run folder), resumably, and export the best one to models/<name>.pt with its manifest."""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

_REPO = Path(__file__).resolve().parents[4]


def register(subparsers: argparse._SubParsersAction) -> None:
    from ..core.depth.network_training import DepthTrainConfig
    d = DepthTrainConfig()
    p = subparsers.add_parser('train-depth', help='train the multi-view depth network', description=__doc__)
    p.add_argument('--name', default='mvdepthnet', help='model name: models/<name>.pt')
    p.add_argument('--run-dir', type=Path, default=Path(d.run_dir), help='caches and resumable checkpoints')
    p.add_argument('--out', type=Path, default=_REPO / 'models', help='where <name>.pt and its manifest go')
    p.add_argument('--train-rooms', type=int, default=d.n_train_rooms)
    p.add_argument('--val-rooms', type=int, default=d.n_val_rooms)
    p.add_argument('--steps', type=int, default=d.steps)
    p.add_argument('--batch-size', type=int, default=d.batch_size)
    p.add_argument('--lr', type=float, default=d.lr)
    p.add_argument('--val-every', type=int, default=d.val_every)
    p.add_argument('--threads', type=int, default=d.threads, help='torch CPU threads')
    p.add_argument('--workers', type=int, default=d.workers, help='processes rendering the training rooms')
    p.add_argument('--device', default=d.device, choices=('auto', 'cpu', 'cuda'))
    p.add_argument('--no-bf16', action='store_true', help='train in float32')
    p.add_argument('--seed', type=int, default=d.seed)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..core.depth.network_training import DepthTrainConfig, train
    config = DepthTrainConfig(run_dir=str(args.run_dir), n_train_rooms=args.train_rooms, n_val_rooms=args.val_rooms,
                              steps=args.steps, batch_size=args.batch_size, lr=args.lr, val_every=args.val_every,
                              seed=args.seed, threads=args.threads, workers=args.workers, bf16=not args.no_bf16,
                              device=args.device)
    command = 'perimeter train-depth ' + ' '.join(shlex.quote(a) for a in sys.argv[2:])
    summary = train(config, command, args.out, args.name, lambda **kw: tqdm(mininterval=5.0, **kw))
    print(json.dumps({'best_step': summary['best_step'], 'validation': summary['validation']}, indent=1))
    return 0
