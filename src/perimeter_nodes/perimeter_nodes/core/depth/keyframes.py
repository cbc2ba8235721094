"""Bounded buffer of recent frames and the choice of multi-view-stereo neighbours for a reference frame
(DeepPerimeter supplementary: neighbours within 0.3 m camera translation and 15 degrees rotation)."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, InputError
from ..types import PosedFrame


@dataclass(frozen=True)
class NeighbourConfig:
    """Which buffered frames may serve as stereo neighbours of a reference frame.

    max_translation_m: largest camera-centre distance to the reference, metres.
    max_rotation_deg: largest relative rotation angle to the reference, degrees.
    min_baseline_m: smallest camera-centre distance, metres, so the cost volume carries parallax.
    max_neighbours: how many neighbours `neighbours` returns at most (largest baselines first).
    stride: `FrameBuffer.add` keeps every `stride`-th frame offered to it.
    buffer_size: frames kept in the buffer (oldest dropped first); bounds memory.
    """

    max_translation_m: float = 0.3
    max_rotation_deg: float = 15.0
    min_baseline_m: float = 0.05
    max_neighbours: int = 4
    stride: int = 1
    buffer_size: int = 30

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_baseline_m < self.max_translation_m:
            raise ConfigError(f'need 0 <= min_baseline_m ({self.min_baseline_m}) < max_translation_m '
                              f'({self.max_translation_m})')
        if not 0.0 < self.max_rotation_deg <= 180.0:
            raise ConfigError(f'max_rotation_deg must be in (0, 180], got {self.max_rotation_deg}')
        for name in ('max_neighbours', 'stride', 'buffer_size'):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f'{name} must be >= 1, got {getattr(self, name)}')


def relative_motion(a_world_T_cam: np.ndarray, b_world_T_cam: np.ndarray) -> tuple[float, float]:
    """Camera-centre distance (metres) and relative rotation angle (degrees) between two 4x4 poses."""
    translation_m = float(np.linalg.norm(a_world_T_cam[:3, 3] - b_world_T_cam[:3, 3]))
    a_R_b_33 = a_world_T_cam[:3, :3].T @ b_world_T_cam[:3, :3]
    cos_angle = np.clip((np.trace(a_R_b_33) - 1.0) / 2.0, -1.0, 1.0)
    return translation_m, float(np.degrees(np.arccos(cos_angle)))


class FrameBuffer:
    """The last `config.buffer_size` kept frames, from which stereo neighbours are chosen.

    Frames are stored as given (the caller may pass frames already downsampled to the working
    resolution to save memory); only every `config.stride`-th frame offered to `add` is kept.
    """

    def __init__(self, config: NeighbourConfig = NeighbourConfig()) -> None:
        self.config = config
        self._frames: deque[PosedFrame] = deque(maxlen=int(config.buffer_size))
        self._offered = 0

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, frame: PosedFrame) -> bool:
        """Offer a frame; returns True when it was kept (every `stride`-th offer is)."""
        world_T_cam = np.asarray(frame.world_T_cam)
        if world_T_cam.shape != (4, 4) or not np.all(np.isfinite(world_T_cam)):
            raise InputError(f'frame at stamp {frame.stamp_ns} has no finite 4x4 world_T_cam: drop frames '
                             'whose pose is unknown before buffering them')
        keep = self._offered % int(self.config.stride) == 0
        self._offered += 1
        if keep:
            self._frames.append(frame)
        return keep

    def neighbours(self, ref: PosedFrame) -> list[PosedFrame]:
        """Buffered frames usable as stereo neighbours of `ref`, largest baseline first.

        A frame qualifies when its camera centre is within [min_baseline_m, max_translation_m] of the
        reference and its rotation to the reference is at most max_rotation_deg; frames with the
        reference's own stamp are skipped. At most `max_neighbours` are returned (possibly none).
        """
        config = self.config
        ref_world_T_cam = np.asarray(ref.world_T_cam, dtype=np.float64)
        candidates: list[tuple[float, PosedFrame]] = []
        for frame in self._frames:
            if frame.stamp_ns == ref.stamp_ns:
                continue
            translation_m, rotation_deg = relative_motion(ref_world_T_cam, np.asarray(frame.world_T_cam))
            if config.min_baseline_m <= translation_m <= config.max_translation_m \
                    and rotation_deg <= config.max_rotation_deg:
                candidates.append((translation_m, frame))
        candidates.sort(key=lambda item: -item[0])
        return [frame for _, frame in candidates[:int(config.max_neighbours)]]
