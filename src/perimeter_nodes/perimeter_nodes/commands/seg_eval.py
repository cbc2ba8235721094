"""`perimeter seg-eval BAG`: wall IoU and wall F1 of the wall segmentation on a bag.

Labels are computed by the segmentation stage wall_seg runs (core.segmentation.labeller; by default
the network, gated by geometry where the bag has depth)
and scored against /groundtruth/labels where the bag has it (synthetic bags), else against geometric
labels from the bag's depth, on the pixels where the geometry is decisive."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

MODES = ('auto', 'network', 'gated', 'geometric')


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser('seg-eval', help='score the wall segmentation on a bag (wall IoU / F1)',
                              description=__doc__)
    p.add_argument('bag', type=Path, help='rosbag2 directory or bare .mcap')
    p.add_argument('--mode', choices=MODES, default='auto',
                   help='auto (default): gated with depth, network without; or force one')
    p.add_argument('--model', default='pspnet_r18', help='models/<MODEL>.pt + <MODEL>.manifest.json')
    p.add_argument('--models-dir', type=Path, default=None, help='folder of the model files (default: models/)')
    p.add_argument('--threads', type=int, default=2, help='torch CPU threads')
    p.add_argument('--stamp-tolerance-ms', type=float, default=20.0)
    p.add_argument('--json', action='store_true', help='print one JSON object instead of a table')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from ..core.errors import BagError
    from ..core.io.bag import BagReader
    from ..core.io.contract import (CAMERA_INFO_TOPIC, DEPTH_TOPIC, GROUNDTRUTH_LABELS_TOPIC, IMAGE_TOPICS,
                                    POSE_TOPIC, read_frames)
    from ..core.segmentation.evaluation import GeometricReferenceConfig, WallScorer, geometric_reference
    from ..core.pipeline import Pipeline, PipelineConfig
    from ..core.segmentation.labeller import LabellerConfig

    reader = BagReader(args.bag)
    image_topic = next((t for t in IMAGE_TOPICS if t in reader.topics), None)
    has_depth, has_labels = DEPTH_TOPIC in reader.topics, GROUNDTRUTH_LABELS_TOPIC in reader.topics
    missing = [t for t, ok in ((' or '.join(IMAGE_TOPICS), image_topic), (POSE_TOPIC, POSE_TOPIC in reader.topics),
                               (CAMERA_INFO_TOPIC, CAMERA_INFO_TOPIC in reader.topics)) if not ok]
    if missing:
        raise BagError(f'{args.bag} lacks {", ".join(missing)}: seg-eval needs images, poses and camera_info')
    if not (has_labels or has_depth):
        raise BagError(f'{args.bag} has neither {GROUNDTRUTH_LABELS_TOPIC} nor {DEPTH_TOPIC}: '
                       'there is no reference to score against')
    mode = ('gated' if has_depth else 'network') if args.mode == 'auto' else args.mode
    if mode in ('gated', 'geometric') and not has_depth:
        raise BagError(f'--mode {mode} needs {DEPTH_TOPIC}, which {args.bag} lacks')

    torch.set_num_threads(args.threads)
    labeller = Pipeline(PipelineConfig(labeller=LabellerConfig(segmenter=mode, model_name=args.model)),
                        models_dir=args.models_dir).labeller
    reference_config = GeometricReferenceConfig()
    reference_segmenter = None if has_labels else reference_config.segmenter()
    scorer = WallScorer()
    for frame in read_frames(args.bag, tolerance_ns=int(args.stamp_tolerance_ms * 1e6),
                             labels_topic=GROUNDTRUTH_LABELS_TOPIC if has_labels else None):
        rgb_hw3, depth_hw, world_T_cam = frame.rgb_hw3, frame.depth_hw, frame.world_T_cam
        intrinsics = frame.intrinsics
        K_33 = intrinsics.scaled(rgb_hw3.shape[1], rgb_hw3.shape[0]).K_33 \
            if (intrinsics.width, intrinsics.height) != (rgb_hw3.shape[1], rgb_hw3.shape[0]) else intrinsics.K_33
        predicted_hw = labeller.label(mode, rgb_hw3, depth_hw, K_33, world_T_cam)
        if has_labels:
            scorer.add(predicted_hw, frame.labels_hw)
        else:
            reference_hw, valid_hw = geometric_reference(reference_segmenter, depth_hw, K_33, world_T_cam,
                                                         reference_config)
            scorer.add(predicted_hw, reference_hw, valid_hw)
    if scorer.n_frames == 0:
        raise BagError(f'no frame of {args.bag} had matching image, pose and depth/label stamps (and camera_info before '
                       'it): check the stamps or raise --stamp-tolerance-ms')
    result = scorer.scores().as_dict()
    result.update(reference='groundtruth' if has_labels else 'geometric', mode=mode, bag=str(args.bag))
    if args.json:
        print(json.dumps(result))
        return 0
    print(f'{args.bag}: {result["n_frames"]} frames, mode {mode}, reference {result["reference"]}')
    for key in ('wall_iou', 'wall_f1', 'precision', 'recall', 'pixel_accuracy'):
        print(f'{key.replace("_", " "):<16} {result[key]:.3f}')
    return 0
