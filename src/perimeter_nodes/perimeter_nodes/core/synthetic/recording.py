"""Writing a synthetic sequence as a contract bag plus its ground truth `<name>.gt.json`."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError
from ..io import messages
from ..io.bag import BagWriter

GROUNDTRUTH_LABELS_TOPIC = '/groundtruth/labels'


def gt_path_for(bag_path: Path) -> Path:
    """`<name>.gt.json` beside a bare `<name>.mcap` file or a `<name>/` bag directory."""
    bag_path = Path(bag_path)
    name = bag_path.name.removesuffix('.mcap')
    return bag_path.with_name(f'{name}.gt.json')


def write_sequence_bag(sequence, path: Path, *, storage: str = 'mcap', compressed: bool = False,
                       jpeg_quality: int = 90, depth_encoding: str | None = '32FC1', labels: bool = True,
                       camera_frame: str = 'camera', progress=None) -> Path:
    """Write `sequence` (a SynthSequence) on the contract topics. Returns the ground-truth path.

    depth_encoding: '32FC1' (metres), '16UC1' (millimetres) or None (RGB-only bag).
    """
    if depth_encoding not in ('32FC1', '16UC1', None):
        raise InputError(f"depth encoding '{depth_encoding}' unknown: use 32FC1, 16UC1 or none")
    intr = sequence.intrinsics
    with BagWriter(path, storage) as bag:
        for (stamp_ns, view), world_T_cam in zip(sequence.frames(), sequence.poses_n44):
            bag.write_msg('/camera/pose', stamp_ns, messages.matrix_to_pose(world_T_cam, stamp_ns, 'map'))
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
    gt_path = gt_path_for(path)
    gt_path.write_text(json.dumps(sequence.ground_truth(), indent=1) + '\n')
    return gt_path
