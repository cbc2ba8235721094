"""Keyframe store of past frames and the choice of multi-view-stereo neighbours for a reference frame
(DeepPerimeter supplementary: neighbours within 0.3 m camera translation and 15 degrees rotation).

A camera that sweeps its view while drifting slowly (a person looking around) produces runs of frames
that differ by rotation only; rotation gives no parallax, so the last N frames often hold no usable
neighbour. The store therefore keeps a frame only when it moved away from the frame stored before it
(`store_min_translation_m` / `store_min_rotation_deg`), so that its fixed capacity spans more
viewpoints, and neighbours are chosen by parallax relative to the scene depth rather than by an
absolute baseline: a 5 cm baseline is plenty at 1 m and little at 4 m.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..config import setting
from ..errors import ConfigError, InputError
from ..types import PosedFrame

DEFAULT_SCENE_DEPTH_M = 2.5  # scene depth assumed for a room before the first depth estimate, metres


@dataclass(frozen=True)
class NeighbourConfig:
    """Which stored frames may serve as stereo neighbours of a reference frame, and which are stored.

    max_translation_m: largest camera-centre distance to the reference, metres.
    max_rotation_deg: largest relative rotation angle to the reference, degrees. 25 rather than the
        paper's 15: a camera that looks around while drifting a few mm per frame (the synthetic
        scans: ~2.5 deg and ~7 mm per frame) has a past frame with 2.5 % parallax within 15 deg
        for ~40 % of its frames but within 25 deg for ~75-90 %; at the 60-70 deg field of view 25 deg
        still leaves ~60 % overlap.
    fallback_rotation_deg: a reference with no neighbour within max_rotation_deg takes neighbours
        within this angle instead (0: never). A camera turning on the spot has no stored frame of
        enough baseline within 25 deg for long stretches: with 25 deg alone, 130 of the 180 keyframe
        candidates of synthetic T room 5001 get no neighbour (and its walls seen while turning no
        depth); with 40 deg, 5. Frames that have a neighbour within 25 deg keep their choice.
    fallback_scene_depth_m: a reference with no neighbour of enough parallax at the scene depth
        given takes those of enough parallax at this depth (metres) when the given one is larger. The
        scene depth is the median of the previous estimate, and far outliers can inflate it: on
        synthetic T room 5001 one classical estimate gave 6.9 m in a room whose walls are 1-4 m
        away, so no stored frame had the 8 cm baseline asked for, no further estimate came to
        correct it, and the next 125 keyframe candidates (8 s of the scan) got no depth.
    min_baseline_m: smallest camera-centre distance to the reference, metres (a floor under the
        parallax test, against pose noise).
    min_parallax: smallest baseline / scene depth (radians of parallax at the scene depth); a neighbour
        below it gives depth errors too large to fuse.
    max_neighbours: how many neighbours `neighbours` returns at most (largest parallax first). 8
        rather than 4: on the 7-Scenes kitchen the classical path keeps 0.60 of the pixels at Rel
        0.151 with 8 against 0.53 at 0.161 with 4 (docs/benchmarks.md "Multi-view-stereo depth"); a capture
        that offers fewer candidates (the HoloLens office: ~3.2 per reference) costs nothing more.
    store_min_translation_m, store_min_rotation_deg: `NeighbourStore.add` keeps a frame when its camera
        moved at least this far (metres) or turned at least this much (degrees) since the last kept one.
    buffer_size: frames kept in the store (oldest dropped first); bounds memory.
    """

    max_translation_m: float = setting(0.3, 'largest neighbour distance to the reference (m)', (0.01, 5.0))
    max_rotation_deg: float = setting(25.0, 'largest neighbour rotation to the reference (deg)', (0.1, 180.0))
    fallback_rotation_deg: float = setting(40.0,
                                           'largest neighbour rotation when none is within max_rotation_deg (deg; '
                                           '0: none)',
                                           (0.0, 180.0))
    fallback_scene_depth_m: float = setting(DEFAULT_SCENE_DEPTH_M,
                                            "parallax test at this depth when none passes at the last estimate's "
                                            "median depth (m)",
                                            (0.1, 100.0))
    min_baseline_m: float = setting(0.02, 'smallest neighbour baseline (m), against pose noise', (0.0, 1.0))
    min_parallax: float = setting(0.012, 'smallest neighbour baseline / scene depth (rad of parallax)', (0.0, 0.5))
    max_neighbours: int = setting(8, 'neighbours per cost volume', (1, 16))
    store_min_translation_m: float = setting(0.01,
                                             'a frame is stored as a neighbour candidate after this much motion (m)',
                                             (0.0, 1.0))
    store_min_rotation_deg: float = setting(2.0, 'or after this much rotation (deg)', (0.0, 90.0))
    buffer_size: int = setting(120, 'frames kept for neighbour search', (2, 500))

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_baseline_m < self.max_translation_m:
            raise ConfigError(f'need 0 <= min_baseline_m ({self.min_baseline_m}) < max_translation_m '
                              f'({self.max_translation_m})')
        if not 0.0 < self.max_rotation_deg <= 180.0:
            raise ConfigError(f'max_rotation_deg must be in (0, 180], got {self.max_rotation_deg}')
        if not (self.fallback_rotation_deg == 0.0 or self.max_rotation_deg <= self.fallback_rotation_deg <= 180.0):
            raise ConfigError(f'fallback_rotation_deg must be 0 (off) or in [max_rotation_deg, 180] '
                              f'= [{self.max_rotation_deg}, 180], got {self.fallback_rotation_deg}')
        if not self.fallback_scene_depth_m > 0.0:
            raise ConfigError(f'fallback_scene_depth_m must be a positive depth in metres, got '
                              f'{self.fallback_scene_depth_m}')
        if not 0.0 <= self.min_parallax < 1.0:
            raise ConfigError(f'min_parallax (baseline / depth) must be in [0, 1), got {self.min_parallax}')
        if self.store_min_translation_m < 0.0 or self.store_min_rotation_deg < 0.0:
            raise ConfigError(f'store_min_translation_m ({self.store_min_translation_m}) and store_min_rotation_deg '
                              f'({self.store_min_rotation_deg}) must be >= 0')
        for name in ('max_neighbours', 'buffer_size'):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f'{name} must be >= 1, got {getattr(self, name)}')


def relative_motion(a_world_T_cam: np.ndarray, b_world_T_cam: np.ndarray) -> tuple[float, float]:
    """Camera-centre distance (metres) and relative rotation angle (degrees) between two 4x4 poses."""
    translation_m = float(np.linalg.norm(a_world_T_cam[:3, 3] - b_world_T_cam[:3, 3]))
    a_R_b_33 = a_world_T_cam[:3, :3].T @ b_world_T_cam[:3, :3]
    cos_angle = np.clip((np.trace(a_R_b_33) - 1.0) / 2.0, -1.0, 1.0)
    return translation_m, float(np.degrees(np.arccos(cos_angle)))


def scene_depth_m(depth_hw: np.ndarray, fallback_m: float = DEFAULT_SCENE_DEPTH_M) -> float:
    """Median of the positive depths of float32 (H, W) `depth_hw` (metres, 0 = empty); `fallback_m`
    when it has none."""
    positive_k = depth_hw[np.isfinite(depth_hw) & (depth_hw > 0)]
    return float(np.median(positive_k)) if positive_k.size else float(fallback_m)


class NeighbourStore:
    """Up to `config.buffer_size` past frames, kept by motion, from which stereo neighbours are chosen.

    Frames are stored as given (the caller may pass frames already downsampled to the working
    resolution to save memory).
    """

    def __init__(self, config: NeighbourConfig = NeighbourConfig()) -> None:
        self.config = config
        self._frames: deque[PosedFrame] = deque(maxlen=int(config.buffer_size))

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, frame: PosedFrame) -> bool:
        """Offer a frame; returns True when it was kept (the first one, then one per
        store_min_translation_m of travel or store_min_rotation_deg of turn)."""
        world_T_cam = np.asarray(frame.world_T_cam)
        if world_T_cam.shape != (4, 4) or not np.all(np.isfinite(world_T_cam)):
            raise InputError(f'frame at stamp {frame.stamp_ns} has no finite 4x4 world_T_cam: drop frames '
                             'whose pose is unknown before storing them')
        if self._frames:
            moved_m, turned_deg = relative_motion(np.asarray(self._frames[-1].world_T_cam), world_T_cam)
            if moved_m < self.config.store_min_translation_m and turned_deg < self.config.store_min_rotation_deg:
                return False
        self._frames.append(frame)
        return True

    def neighbours(self, ref: PosedFrame, scene_depth_m: float) -> list[PosedFrame]:
        """Stored frames usable as stereo neighbours of `ref`, largest parallax first.

        A frame qualifies when its camera centre is within [min_baseline_m, max_translation_m] of the
        reference, its baseline / scene_depth_m is at least min_parallax, and its rotation to the
        reference is at most max_rotation_deg (or, when no frame qualifies, fallback_rotation_deg);
        when none qualifies at all, the parallax test is retried at fallback_scene_depth_m if that is
        the smaller depth; frames with the reference's own stamp are skipped. At most `max_neighbours` are returned
        (possibly none).

        Args:
            ref: the reference frame (world_T_cam 4x4, metres).
            scene_depth_m: typical depth of the scene the reference sees, metres (e.g. the median of the
                previous depth estimate).
        """
        if not scene_depth_m > 0.0:
            raise InputError(f'scene_depth_m must be a positive depth in metres, got {scene_depth_m}')
        config = self.config
        candidates = self._candidates(ref, scene_depth_m)
        if not candidates and scene_depth_m > config.fallback_scene_depth_m:
            candidates = self._candidates(ref, config.fallback_scene_depth_m)
        candidates.sort(key=lambda item: -item[0])
        return [frame for _, _, frame in candidates[:int(config.max_neighbours)]]

    def _candidates(self, ref: PosedFrame, scene_depth_m: float) -> list[tuple[float, float, PosedFrame]]:
        """(translation m, rotation deg, frame) of the stored frames that qualify at scene_depth_m,
        within max_rotation_deg or, when none is, within fallback_rotation_deg."""
        config = self.config
        min_baseline_m = max(config.min_baseline_m, config.min_parallax * scene_depth_m)
        ref_world_T_cam = np.asarray(ref.world_T_cam, dtype=np.float64)
        in_reach: list[tuple[float, float, PosedFrame]] = []
        for frame in self._frames:
            if frame.stamp_ns == ref.stamp_ns:
                continue
            translation_m, rotation_deg = relative_motion(ref_world_T_cam, np.asarray(frame.world_T_cam))
            if min_baseline_m <= translation_m <= config.max_translation_m:
                in_reach.append((translation_m, rotation_deg, frame))
        return [c for c in in_reach if c[1] <= config.max_rotation_deg] \
            or [c for c in in_reach if c[1] <= config.fallback_rotation_deg]
