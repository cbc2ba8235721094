"""Wall segmentation benchmark: PSPNet speed for both backbones and wall IoU / F1 on held-out frames.

    .venv/bin/python benchmarks/seg_bench.py [--data DIR] [--rooms 10] [--frames-per-room 10] [--skip-accuracy]
        [--input WxH]

(a) speed: median (and minimum) ms of >= 10 forwards (after 2 warm-up runs) of an input of the
    network's input size (`--input`, default NetworkSegConfig's) with torch.set_num_threads(2)
    (`--threads`), for every preset (random weights: speed does not depend on them), as trained and
    as `inference_copy` (what NetworkSegmenter runs) taking turns, and of the whole
    `NetworkSegmenter.segment` call (resize, softmax, labels) with the shipped light model.
(b) accuracy of the shipped light model (models/pspnet_r18.pt), dataset-level wall IoU / F1:
    - synthetic: `--rooms` x `--frames-per-room` random views at 320x256 of rooms drawn with seed
      SYNTHETIC_TEST_SEED (training used SYNTHETIC_TRAIN_SEED rooms, model selection
      SYNTHETIC_VAL_SEED ones), against the exact rendered labels on every pixel;
    - real: the second half (in frame order) of each capture, never trained or validated on (training
      used even frames of the first half, validation odd ones), resized to 320x256, against the
      geometric labels from the sensor depth (`geometric_reference`, scored where the geometry is
      decisive).
    Rows: the network alone (RGB only), gated by geometry (RGB-D, as wall_seg with depth), and the
    geometric labeller alone (synthetic only: on real frames it is the reference itself).
(c) the wall/floor contact of the network's labels on the synthetic frames, column by column, as
    the RGB-only floor scan reads it (`ContactScorer`): recall within 2 px, median error, and the
    share of contacts where the reference's floor ends on furniture; on the real held-out frames
    each contact is a range on the floor plane, checked against the sensor depth of the wall above
    it (`RangeContactScorer`: the share within 10 %, the median relative error, contacts a frame).
    A network with a layout head is scored twice: on its classes alone, and as the floor scan reads
    it, each contact only where the layout (the empty room's floor) lets it stand (against the
    synthetic room's labels and layout).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')   # before torch: no spinning threads on a shared CPU

import numpy as np  # noqa: E402
import torch  # noqa: E402

from perimeter_nodes.core.segmentation.data import IGNORE_LABEL, cached_pseudo_labels, synthetic_frames  # noqa: E402
from perimeter_nodes.core.segmentation.evaluation import (ContactScorer, RangeContactScorer,  # noqa: E402
                                                          WallScorer, reference_floor_z)
from perimeter_nodes.core.segmentation.labeller import Labeller, LabellerConfig, NetworkSegConfig  # noqa: E402
from perimeter_nodes.core.segmentation.network import NetworkSegmenter  # noqa: E402
from perimeter_nodes.core.segmentation.pspnet import PRESETS, PSPNet, inference_copy  # noqa: E402
from perimeter_nodes.core.segmentation.training import SYNTHETIC_TEST_SEED  # noqa: E402
from perimeter_nodes.core.segmentation.weights import default_models_dir  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CAPTURES = (('hololens_office', 'hololens'), ('7scenes_redkitchen', '7scenes'))
WIDTH, HEIGHT = 320, 256
CONTACT_SOURCES = {'classes': 'its floor and wall classes', 'layout': "its classes, where its layout lets them stand"}


def default_data_dir() -> Path:
    return Path(os.environ.get('PERIMETER_SHARED_DATA', REPO.parent / 'shared' / 'data'))


def forward_ms(models: dict[str, PSPNet], runs: int, input_wh: tuple[int, int]) -> dict[str, tuple[float, float]]:
    """Median and minimum ms of `runs` forwards of a 1x3xHxW input by each model, the models taking
    turns (so that a machine's drift weighs on each alike)."""
    rgb_b3hw = torch.randn(1, 3, input_wh[1], input_wh[0])
    times_ms = {name: [] for name in models}
    with torch.inference_mode():
        for i in range(runs + 2):
            for name, model in models.items():
                start = time.perf_counter()
                model(rgb_b3hw)
                if i >= 2:
                    times_ms[name].append(1000.0 * (time.perf_counter() - start))
    return {name: (statistics.median(t), min(t)) for name, t in times_ms.items()}


def segmenter_ms(segmenter: NetworkSegmenter, runs: int) -> float:
    """Median ms of `runs` NetworkSegmenter.segment calls on a HEIGHTxWIDTH RGB image."""
    rgb_hw3 = np.random.default_rng(0).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    times_ms = []
    for i in range(runs + 2):
        start = time.perf_counter()
        segmenter.segment(rgb_hw3)
        if i >= 2:
            times_ms.append(1000.0 * (time.perf_counter() - start))
    return statistics.median(times_ms)


def synthetic_scores(labeller: Labeller, rooms: int,
                     frames_per_room: int) -> tuple[dict[str, WallScorer], dict[str, ContactScorer]]:
    """Wall scores of each labeller and the network's contact scores on the synthetic test rooms:
    'classes', its wall/floor labels; 'layout' (a network with a layout head), the same with the
    contacts its layout denies taken out, as the floor scan reads them."""
    scorers = {mode: WallScorer() for mode in ('network', 'gated', 'geometric')}
    contacts = {'classes': ContactScorer(), 'layout': ContactScorer()}
    for i, frame in enumerate(synthetic_frames(SYNTHETIC_TEST_SEED, rooms, frames_per_room, WIDTH, HEIGHT)):
        if i % frames_per_room == 0:     # a new room: fresh floor/ceiling tracking
            labeller.reset()
        for mode, scorer in scorers.items():
            labels_hw, layout_hw = labeller.label_with_layout(mode, frame.rgb_hw3, frame.depth_hw, frame.K_33,
                                                              frame.world_T_cam)
            scorer.add(labels_hw, frame.labels_hw)
            if mode == 'network':
                contacts['classes'].add(labels_hw, frame.labels_hw)
                if layout_hw is not None:
                    contacts['layout'].add(labels_hw, frame.labels_hw, layout_hw, frame.layout_hw.astype(bool),
                                           camera=(frame.K_33, frame.world_T_cam, 0.0))   # the synthetic floor: z = 0
    return scorers, contacts if labeller.network.model.config.layout_head else {'classes': contacts['classes']}


def real_scores(labeller: Labeller, arrays: dict) -> tuple[dict[str, WallScorer], dict[str, RangeContactScorer]]:
    """Wall scores on a capture's held-out frames, against the geometric labels of its sensor depth,
    and the network's wall/floor contacts ('classes', and 'layout' for a network with a layout
    head) checked against that depth (the floor where the reference's floor pixels are)."""
    scorers = {mode: WallScorer() for mode in ('network', 'gated')}
    depth_nhw = arrays['test_depth_mm_nhw'].astype(np.float32) * np.float32(0.001)
    floor_z_m = reference_floor_z(arrays['test_labels_nhw'], depth_nhw, arrays['test_K_n33'],
                                  arrays['test_world_T_cam_n44'])
    contacts = {'classes': RangeContactScorer(floor_z_m), 'layout': RangeContactScorer(floor_z_m)}
    labeller.reset()
    for rgb_hw3, reference_hw, depth_hw, K_33, world_T_cam in zip(
            arrays['test_rgb_nhw3'], arrays['test_labels_nhw'], depth_nhw, arrays['test_K_n33'],
            arrays['test_world_T_cam_n44']):
        valid_hw = reference_hw != IGNORE_LABEL
        for mode, scorer in scorers.items():
            labels_hw, layout_hw = labeller.label_with_layout(mode, rgb_hw3, depth_hw, K_33, world_T_cam)
            scorer.add(labels_hw, reference_hw, valid_hw)
            if mode == 'network':
                contacts['classes'].add(labels_hw, depth_hw, K_33, world_T_cam)
                if layout_hw is not None:
                    contacts['layout'].add(labels_hw, depth_hw, K_33, world_T_cam, layout_hw)
    return scorers, contacts if labeller.network.model.config.layout_head else {'classes': contacts['classes']}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', type=Path, default=default_data_dir(), help='folder of the real captures')
    parser.add_argument('--cache', type=Path, default=REPO / 'runs' / 'seg', help='pseudo-label caches')
    parser.add_argument('--rooms', type=int, default=10)
    parser.add_argument('--frames-per-room', type=int, default=10)
    parser.add_argument('--runs', type=int, default=15, help='timed forwards per model (>= 10)')
    parser.add_argument('--threads', type=int, default=2, help='torch CPU threads (the benchmark setting is 2)')
    parser.add_argument('--skip-accuracy', action='store_true')
    parser.add_argument('--input', type=lambda text: tuple(int(v) for v in text.split('x')),
                        default=NetworkSegConfig().input_wh, help="the network's input size WxH")
    parser.add_argument('--update-manifest', action='store_true',
                        help="store the accuracy table under metrics.heldout of models/pspnet_r18.manifest.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    print(f'## speed: 1x3x{args.input[1]}x{args.input[0]}, torch {torch.__version__}, {args.threads} threads, '
          f'{args.runs} runs, '
          f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs\n')
    print('| model | backbone | output stride | parameters (M) | forward ms, median (min) | '
          'inference copy (batch norms folded, channels-last): median (min) |')
    print('|---|---|---|---|---|---|')
    for name, config in PRESETS.items():
        model = PSPNet(config).eval()
        n_params = sum(p.numel() for p in model.parameters()) / 1e6
        times = forward_ms({'plain': model, 'copy': inference_copy(model)}, args.runs, args.input)
        print(f'| {name} | {config.backbone} (width {config.base_width}) | {config.output_stride} | {n_params:.1f} | '
              f'{times["plain"][0]:.1f} ({times["plain"][1]:.1f}) | {times["copy"][0]:.1f} ({times["copy"][1]:.1f}) |',
              flush=True)
    labeller = Labeller(LabellerConfig(segmenter='gated', model_name='pspnet_r18',
                                       network=NetworkSegConfig(input_wh=args.input)))
    print(f'\nNetworkSegmenter.segment (pspnet_r18, {WIDTH}x{HEIGHT} RGB at {args.input[0]}x{args.input[1]} '
          '-> labels): '
          f'{segmenter_ms(labeller.network, args.runs):.1f} ms median\n', flush=True)
    if args.skip_accuracy:
        return 0

    print('## accuracy of pspnet_r18: wall IoU / wall F1 (dataset-level pixel counts)\n')
    print('| held-out set | frames | network (RGB) | gated (RGB-D) | geometric (depth) |')
    print('|---|---|---|---|---|')
    heldout, real_contacts = {}, {}
    scorers, contacts = synthetic_scores(labeller, args.rooms, args.frames_per_room)
    heldout[f'synthetic_seed{SYNTHETIC_TEST_SEED}'] = {mode: s.scores().as_dict() for mode, s in scorers.items()}
    cells = [f'{s.scores().wall_iou:.3f} / {s.scores().wall_f1:.3f}' for s in scorers.values()]
    print(f'| synthetic, seed {SYNTHETIC_TEST_SEED}, {args.rooms} rooms, vs exact labels | '
          f'{scorers["network"].n_frames} | ' + ' | '.join(cells) + ' |', flush=True)
    for folder, fmt in CAPTURES:
        if not (args.data / folder).is_dir():
            print(f'| {folder}: skipped, {args.data / folder} not found (set PERIMETER_SHARED_DATA) | | | | |')
            continue
        arrays = cached_pseudo_labels(args.cache / f'pseudo_{folder}_{WIDTH}x{HEIGHT}.npz', fmt, args.data / folder,
                                      WIDTH, HEIGHT)
        scorers, real_contacts[folder] = real_scores(labeller, arrays)
        heldout[f'real_{folder}_second_half'] = {mode: s.scores().as_dict() for mode, s in scorers.items()}
        for name, scorer in real_contacts[folder].items():
            heldout[f'real_{folder}_second_half'][f'network_contacts_{name}'] = scorer.scores().as_dict()
        cells = [f'{s.scores().wall_iou:.3f} / {s.scores().wall_f1:.3f}' for s in scorers.values()]
        print(f'| {folder}, second half, vs geometric labels of sensor depth | {scorers["network"].n_frames} | '
              + ' | '.join(cells) + ' | (reference) |', flush=True)
    print()
    for name, scorer in contacts.items():
        c = scorer.scores()
        heldout[f'synthetic_seed{SYNTHETIC_TEST_SEED}'][f'network_contacts_{name}'] = c.as_dict()
        print(f'The wall/floor contact of the network (RGB, {CONTACT_SOURCES[name]}) on the synthetic set, per '
              f'image column at {WIDTH}x{HEIGHT}: {c.n_reference} contacts, recall within {c.tolerance_px:g} px '
              f'{c.recall:.3f}, median error {c.median_error_px:.2f} px, false contacts {c.false_rate:.3f}')
    for folder, scorers in real_contacts.items():
        for name, scorer in scorers.items():
            r = scorer.scores()
            print(f'The network\'s wall/floor contacts ({CONTACT_SOURCES[name]}) on {folder} (second half), each a '
                  f'range on the floor plane against the sensor depth on the wall above it: '
                  f'{r.contacts_per_frame:.0f} contacts a frame (of {WIDTH} columns), {r.within_tolerance:.3f} of '
                  f'{r.n_checked} within {r.tolerance:.0%}, median error {r.median_error:.3f}')
    if args.update_manifest:
        manifest_path = default_models_dir() / 'pspnet_r18.manifest.json'
        manifest = json.loads(manifest_path.read_text())
        manifest['metrics']['heldout'] = heldout
        manifest_path.write_text(json.dumps(manifest, indent=1) + '\n')
        print(f'\nheld-out scores written to {manifest_path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
