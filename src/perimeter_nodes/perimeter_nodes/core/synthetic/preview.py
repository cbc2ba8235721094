"""Look at a synthetic sequence: a PNG with the top-down plan and path, frames, depth and labels.

    python -m perimeter_nodes.core.synthetic.preview --seed 3 --kind L --out /tmp/room.png
"""
from __future__ import annotations

import argparse

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend is chosen first)
import numpy as np  # noqa: E402

from .rooms import FLOORPLAN_KINDS  # noqa: E402
from .sequence import SynthConfig, SynthSequence, generate  # noqa: E402
from .trajectory import PATH_KINDS  # noqa: E402

N_SHOWN = 6


def plot_sequence(sequence: SynthSequence, out_path: str) -> None:
    """Write the preview figure of `sequence` to `out_path` (PNG)."""
    plan = sequence.plan
    shown = np.linspace(0, len(sequence) - 1, N_SHOWN).round().astype(int)
    views = [sequence.render_frame(int(i)) for i in shown]
    figure = plt.figure(figsize=(4 * (N_SHOWN // 2 + 2), 9))
    grid = figure.add_gridspec(3, N_SHOWN // 2 + 2)
    top = figure.add_subplot(grid[:, :2])
    outline_n2 = np.vstack([plan.polygon_n2, plan.polygon_n2[:1]])
    top.plot(outline_n2[:, 0], outline_n2[:, 1], 'k-', lw=2)
    for i, (x, y) in enumerate(plan.polygon_n2):
        top.annotate(str(i), (x, y), fontsize=8)
    for segment_22 in plan.interior_walls_k22:
        top.plot(segment_22[:, 0], segment_22[:, 1], 'k-', lw=4)
    for footprint_m2 in sequence.scene.furniture_footprints_m2:
        top.fill(footprint_m2[:, 0], footprint_m2[:, 1], color='tan')
    positions_n3 = sequence.poses_n44[:, :3, 3]
    forward_n3 = sequence.poses_n44[:, :3, 2]
    top.plot(positions_n3[:, 0], positions_n3[:, 1], 'b.-', ms=2, lw=0.5)
    every = max(1, len(sequence) // 60)
    top.quiver(positions_n3[::every, 0], positions_n3[::every, 1], forward_n3[::every, 0], forward_n3[::every, 1],
               color='r', scale=30, width=0.003)
    top.plot(*positions_n3[shown, :2].T, 'go')
    top.set_aspect('equal')
    top.set_title(f'seed {sequence.config.seed}: {plan.kind}, {len(sequence)} frames, '
                  f'{len(plan.openings)} openings, height {plan.height_m:.2f} m')
    for k, (index, view) in enumerate(zip(shown, views)):
        axis = figure.add_subplot(grid[k // (N_SHOWN // 2), 2 + k % (N_SHOWN // 2)])
        axis.imshow(view.rgb_hw3)
        axis.set_title(f'frame {index}')
        axis.axis('off')
    for k, view in enumerate(views[: N_SHOWN // 2]):
        axis = figure.add_subplot(grid[2, 2 + k])
        axis.imshow(np.hstack([view.depth_hw / max(view.depth_hw.max(), 1e-6),
                               view.labels_hw / 3.0]), cmap='viridis')
        axis.set_title('depth | labels')
        axis.axis('off')
    figure.tight_layout()
    figure.savefig(out_path, dpi=70)
    plt.close(figure)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--kind', choices=FLOORPLAN_KINDS, default=None)
    parser.add_argument('--path-kind', choices=PATH_KINDS, default=None)
    parser.add_argument('--frames', type=int, default=200)
    parser.add_argument('--width', type=int, default=320)
    parser.add_argument('--height', type=int, default=240)
    parser.add_argument('--no-clutter', action='store_true')
    parser.add_argument('--out', default='synth_preview.png')
    args = parser.parse_args(argv)
    config = SynthConfig(seed=args.seed, kind=args.kind, n_frames=args.frames, width=args.width,
                         height=args.height, clutter=not args.no_clutter, path_kind=args.path_kind)
    plot_sequence(generate(config), args.out)
    print(args.out)


if __name__ == '__main__':
    main()
