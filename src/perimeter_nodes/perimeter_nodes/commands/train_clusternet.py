"""`perimeter train-clusternet`: train ClusterNet on synthetic rooms (resumable), then export the
best weights and their manifest to models/.

Run it again with the same options to resume an interrupted run; --export-only writes the best
checkpoint so far to the models folder without training further. --init-from fine-tunes given
weights (e.g. the shipped models/clusternet.pt) instead of training from scratch; the manifest then
records those weights' sha256 and commands too. Also runnable as
`python -m perimeter_nodes.commands.train_clusternet [options]`.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

_REPO = Path(__file__).resolve().parents[4]
COMMAND = 'train-clusternet'


def register(subparsers: argparse._SubParsersAction) -> None:
    from ..core.clusternet.training import TrainConfig
    defaults = TrainConfig()
    parser = subparsers.add_parser(COMMAND, help='train the learned wall clusterer (ClusterNet)',
                                   description=__doc__)
    parser.add_argument('--run-dir', type=Path, default=_REPO / 'runs' / 'clusternet',
                        help='checkpoints, data cache and log (default: runs/clusternet, git-ignored)')
    parser.add_argument('--models-dir', type=Path, default=_REPO / 'models',
                        help='where the exported weights and manifest go (default: models/)')
    parser.add_argument('--n-train', type=int, default=defaults.n_train, help='training clouds (seeds 0..n-1)')
    parser.add_argument('--n-val', type=int, default=defaults.n_val, help='validation clouds (seeds 20000+)')
    parser.add_argument('--n-extra-train', type=int, default=defaults.n_extra_train,
                        help='extra training clouds of chain, L, T and U rooms (seeds 40000+)')
    parser.add_argument('--n-extra-val', type=int, default=defaults.n_extra_val,
                        help='extra validation clouds of chain, L, T and U rooms (seeds 60000+)')
    parser.add_argument('--init-from', type=Path, default=None,
                        help='fine-tune these weights (a clusternet.pt) instead of a random initialisation')
    parser.add_argument('--steps', type=int, default=defaults.steps, help='optimiser steps')
    parser.add_argument('--batch-size', type=int, default=defaults.batch_size, help='clouds per step')
    parser.add_argument('--train-points', type=int, default=defaults.train_points,
                        help='random points of each cloud per training step (validation uses all)')
    parser.add_argument('--lr', type=float, default=defaults.lr, help='Adam learning rate (cosine decay)')
    parser.add_argument('--n-clusters', type=int, default=defaults.n_clusters, help='k plane clusters (+1 no-plane)')
    parser.add_argument('--val-every', type=int, default=defaults.val_every, help='steps between validations')
    parser.add_argument('--val-subset', type=int, default=defaults.val_subset,
                        help='validation clouds used during training (all of them at export)')
    parser.add_argument('--fp32', action='store_true', help='float32 forward passes (default: bfloat16 autocast)')
    parser.add_argument('--seed', type=int, default=defaults.seed, help='seed of initialisation, order, augmentation')
    parser.add_argument('--threads', type=int, default=None, help='torch CPU threads (default: torch default)')
    parser.add_argument('--device', default=None, help='torch device (default: cuda when present, else cpu)')
    parser.add_argument('--export-only', action='store_true', help='export the best checkpoint, do not train')
    parser.add_argument('--no-export', action='store_true', help='train only, do not write models/')
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from ..core.clusternet.training import TrainConfig, export_best, train
    from ..core.training import training_device

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = str(training_device(args.device))

    def progress(iterable=None, total=None, initial=0):
        desc = 'train' if iterable is None else 'data'
        return tqdm(iterable, total=total, initial=initial, mininterval=5.0, desc=desc)

    def log(line: str) -> None:
        tqdm.write(line)
        with open(args.run_dir / 'log.jsonl' if line.startswith('{') else args.run_dir / 'log.txt', 'a') as stream:
            stream.write(line + '\n')

    if not args.export_only:
        config = TrainConfig(n_train=args.n_train, n_val=args.n_val, steps=args.steps, batch_size=args.batch_size,
                             train_points=args.train_points,
                             lr=args.lr, n_clusters=args.n_clusters, val_every=args.val_every,
                             val_subset=args.val_subset, seed=args.seed, bf16=not args.fp32,
                             n_extra_train=args.n_extra_train, n_extra_val=args.n_extra_val,
                             init_from=None if args.init_from is None else str(args.init_from))
        options = sys.argv[sys.argv.index(COMMAND) + 1:] if COMMAND in sys.argv else sys.argv[1:]
        command = shlex.join(['perimeter', COMMAND, *options])
        args.run_dir.mkdir(parents=True, exist_ok=True)
        log(f'device {device}, torch threads {torch.get_num_threads()}, command: {command}')
        train(config, args.run_dir, command, device, progress, log)
    if not args.no_export:
        manifest = export_best(args.run_dir, args.models_dir, device, log)
        raw, split = manifest['validation']['raw'], manifest['validation']['split']
        print(f'validation on {manifest["validation"]["n_clouds"]} clouds: loss {manifest["validation"]["loss"]:.4f}; '
              f'purity {split["purity"]:.3f} (raw {raw["purity"]:.3f}), merged walls {split["merged_fraction"]:.3f} '
              f'(raw {raw["merged_fraction"]:.3f})')
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m perimeter_nodes.commands.train_clusternet` (same options)."""
    parser = argparse.ArgumentParser(prog='perimeter')
    register(parser.add_subparsers(dest='command', required=True))
    args = parser.parse_args([COMMAND, *(sys.argv[1:] if argv is None else argv)])
    from ..core.errors import PerimeterError
    try:
        return int(args.func(args) or 0)
    except PerimeterError as err:
        print(f'perimeter {COMMAND}: error: {err}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
