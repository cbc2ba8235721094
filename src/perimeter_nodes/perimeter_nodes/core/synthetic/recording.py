"""Writing a synthetic sequence as a contract bag plus its ground truth `<name>.gt.json`."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import messages
from ..io.bag import BagWriter

GROUNDTRUTH_LABELS_TOPIC = '/groundtruth/labels'


def gt_path_for(bag_path: Path) -> Path:
    """`<name>.gt.json` beside a bare `<name>.mcap` file or a `<name>/` bag directory."""
    bag_path = Path(bag_path)
    name = bag_path.name.removesuffix('.mcap')
    return bag_path.with_name(f'{name}.gt.json')


def write_ground_truth(path: Path, polygon_n2: np.ndarray, height_m: float, frame_id: str = 'map') -> Path:
    path.write_text(json.dumps({'frame_id': frame_id, 'polygon': np.round(polygon_n2, 6).tolist(),
                                'height': round(float(height_m), 6)}, indent=1))
    return path


def write_sequence_bag(sequence, path: Path, *, storage: str = 'mcap', compressed: bool = False,
                       jpeg_quality: int = 90, depth_encoding: str | None = '32FC1', labels: bool = True,
                       camera_frame: str = 'camera', world_frame: str = 'map', progress=None) -> Path:
    """Write `sequence` (a SynthSequence) on the contract topics. Returns the ground-truth path.

    depth_encoding: '32FC1' (metres), '16UC1' (millimetres) or None (RGB-only bag).
    """
    if depth_encoding not in ('32FC1', '16UC1', None):
        raise InputError(f"depth encoding '{depth_encoding}' unknown: use 32FC1, 16UC1 or none")
    intr = sequence.intrinsics
    with BagWriter(path, storage) as bag:
        for stamp_ns, world_T_cam, view in sequence.frames():
            bag.write_msg('/camera/pose', stamp_ns, messages.matrix_to_pose(world_T_cam, stamp_ns, world_frame))
            bag.write_msg('/camera/camera_info', stamp_ns, messages.intrinsics_to_camera_info(intr, stamp_ns,
                                                                                            camera_frame))
            if compressed:
                bag.write_msg('/camera/image_raw/compressed', stamp_ns,
                              messages.rgb_to_compressed(view.rgb_hw3, stamp_ns, camera_frame, 'jpeg', jpeg_quality))
            else:
                bag.write_msg('/camera/image_raw', stamp_ns, messages.rgb_to_image(view.rgb_hw3, stamp_ns, camera_frame))
            if depth_encoding == '32FC1':
                bag.write_msg('/camera/depth/image_raw', stamp_ns,
                              messages.depth_to_image(view.depth_hw, stamp_ns, camera_frame))
            elif depth_encoding == '16UC1':
                bag.write_msg('/camera/depth/image_raw', stamp_ns,
                              messages.depth_mm_to_image(view.depth_hw, stamp_ns, camera_frame))
            if labels:
                bag.write_msg(GROUNDTRUTH_LABELS_TOPIC, stamp_ns,
                              messages.labels_to_image(view.labels_hw, stamp_ns, camera_frame))
            if progress is not None:
                progress.update(1)
    return write_ground_truth(gt_path_for(path), sequence.plan.polygon_n2, sequence.plan.height_m, world_frame)
