"""Writing a synthetic sequence as a contract bag plus its ground truth `<name>.gt.json`."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

from ..io.contract import write_frames
from ..types import PosedFrame


def gt_path_for(bag_path: Path) -> Path:
    """`<name>.gt.json` beside a bare `<name>.mcap` file or a `<name>/` bag directory."""
    bag_path = Path(bag_path)
    return bag_path.with_name(f'{bag_path.name.removesuffix(".mcap")}.gt.json')


def sequence_frames(sequence) -> Iterator[PosedFrame]:
    """The rendered frames of a SynthSequence as posed frames (the poses the stream reports),
    ground-truth labels attached."""
    for (stamp_ns, view), world_T_cam in zip(sequence.frames(), sequence.published_poses_n44):
        yield PosedFrame(stamp_ns, view.rgb_hw3, sequence.intrinsics, world_T_cam, view.depth_hw, view.labels_hw)


def write_sequence_bag(sequence, path: Path, *, storage: str = 'mcap', compressed: bool = False,
                       jpeg_quality: int = 90, depth_encoding: str | None = '32FC1', progress=None) -> Path:
    """Write `sequence` (a SynthSequence) as a contract bag; returns the ground-truth path.

    depth_encoding: '32FC1' (metres), '16UC1' (millimetres) or None (RGB-only bag)."""
    write_frames(sequence_frames(sequence), path, storage=storage, compressed=compressed, jpeg_quality=jpeg_quality,
                 depth_encoding=depth_encoding, progress=progress)
    gt_path = gt_path_for(path)
    gt_path.write_text(json.dumps(sequence.ground_truth(), indent=1) + '\n')
    return gt_path
