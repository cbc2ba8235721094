"""The multi-view-stereo depth stage: posed colour frames in, depth of the keyframes out.

Each frame is offered in stream order. A frame is a keyframe after `keyframe_min_translation_m` of
travel or `keyframe_min_rotation_deg` of turn since the last keyframe whose depth was estimated; a
keyframe takes its neighbours from the past frames of a `NeighbourStore` (parallax at the scene
depth, which is the median of the previous estimate), its depth from the classical winner-take-all
path or the MVDepthNet-style network, and keeps only the pixels that the last few keyframes' depth
maps confirm (`ConsistencyFilter`; the first keyframe's depth is all 0). Pixels without a confident
depth are 0, never guessed. Every frame, keyframe or not, is offered to the store.

The mvs_depth node, `perimeter depth-eval`, the depth network's training data, the depth benchmark
and `core.pipeline.Pipeline` all run this one class.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from ..config import setting
from ..errors import ConfigError, InputError
from ..types import PosedFrame
from . import DEFAULT_DEPTH_MODEL, METHODS, DepthEstimator, make_depth_estimator
from .classical import ClassicalConfig, DepthEstimate
from .consistency import ConsistencyConfig, ConsistencyFilter
from .keyframes import DEFAULT_SCENE_DEPTH_M, NeighbourConfig, NeighbourStore, relative_motion, scene_depth_m
from .network import NetworkDepthConfig


class StereoStatus(StrEnum):
    """What became of one frame offered to `StereoDepth.process`."""

    DEPTH = 'depth'                     # a keyframe whose depth was estimated
    NOT_KEYFRAME = 'not_keyframe'       # too little motion since the last keyframe
    NO_NEIGHBOURS = 'no_neighbours'     # a keyframe with no stored frame of enough parallax
    FAILED = 'mvs_failed'               # the estimator refused the frame (InputError)
    NOT_NEEDED = 'not_needed'           # not offered: nothing downstream uses stereo depth now (Pipeline)


@dataclass(frozen=True)
class StereoConfig:
    """method: 'classical' (no weights) or 'network' (models/<model_name>.pt); classical / network:
    the method's settings; neighbours: the keyframe store and neighbour policy; consistency: the
    multi-view consistency filter (None: the raw estimate, as `depth-eval --no-consistency` scores);
    keyframe_min_translation_m / keyframe_min_rotation_deg: a new keyframe after this much motion."""

    method: str = setting('classical',
                          'classical (no weights) or network (the MVDepthNet of models/)',
                          choices=METHODS, name='mvs_method', runtime=True)
    model_name: str = setting(DEFAULT_DEPTH_MODEL, 'network: depth model in models/', runtime=True)
    classical: ClassicalConfig = field(default_factory=ClassicalConfig)
    network: NetworkDepthConfig = field(default_factory=NetworkDepthConfig)
    neighbours: NeighbourConfig = field(default_factory=NeighbourConfig)
    consistency: ConsistencyConfig | None = field(default_factory=ConsistencyConfig)
    keyframe_min_translation_m: float = setting(0.05, 'a new MVS keyframe after this much motion (m)', (0.0, 5.0))
    keyframe_min_rotation_deg: float = setting(3.0, 'or after this much rotation (deg)', (0.0, 180.0))

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f'unknown depth method {self.method!r}: use one of {", ".join(METHODS)}')
        if self.keyframe_min_translation_m < 0 or self.keyframe_min_rotation_deg < 0:
            raise ConfigError(f'keyframe_min_translation_m ({self.keyframe_min_translation_m}) and '
                              f'keyframe_min_rotation_deg ({self.keyframe_min_rotation_deg}) must be >= 0')


@dataclass(frozen=True)
class StereoResult:
    """status; depth_hw: float32 (H, W) metres at the working resolution, 0 = none (status DEPTH:
    the consistent depth); estimate: the raw estimate (status DEPTH); neighbours: how many were used;
    message: why, for NO_NEIGHBOURS and FAILED."""

    status: StereoStatus
    depth_hw: np.ndarray | None = None
    estimate: DepthEstimate | None = None
    neighbours: int = 0
    message: str = ''


class StereoDepth:
    """The stage's state over one stream: the neighbour store, the last keyframe's pose, the scene
    depth and the consistency history.

    estimator: a `(ref, neighbours) -> DepthEstimate` to use instead of loading the config's method
    (the mvs_depth node falls back to the classical one when the network cannot be loaded).

    Raises:
        ModelError: method 'network' and models/<model_name>.pt is missing or corrupt.
    """

    def __init__(self, config: StereoConfig = StereoConfig(), estimator: DepthEstimator | None = None) -> None:
        self.config = config
        if estimator is None:
            method_config = config.network if config.method == 'network' else config.classical
            estimator = make_depth_estimator(config.method, method_config, config.model_name)
        self.estimator = estimator
        self.store = NeighbourStore(config.neighbours)
        self.consistency = None if config.consistency is None else ConsistencyFilter(config.consistency)
        self.scene_depth_m = DEFAULT_SCENE_DEPTH_M
        self.last_keyframe_T: np.ndarray | None = None

    def is_keyframe(self, world_T_cam: np.ndarray) -> bool:
        if self.last_keyframe_T is None:
            return True
        moved_m, turned_deg = relative_motion(self.last_keyframe_T, world_T_cam)
        return moved_m >= self.config.keyframe_min_translation_m or turned_deg >= self.config.keyframe_min_rotation_deg

    def select(self, frame: PosedFrame, keyframe: bool | None = None) -> list[PosedFrame] | None:
        """The stereo neighbours of `frame` (largest parallax first; possibly none), or None when it
        is not a keyframe; the frame is then offered to the store. keyframe: decide by motion (None)
        or take every frame given True as a reference (e.g. every S-th frame of an evaluation)."""
        keyframe = self.is_keyframe(np.asarray(frame.world_T_cam)) if keyframe is None else keyframe
        neighbours = self.store.neighbours(frame, self.scene_depth_m) if keyframe else None
        self.store.add(frame)
        return neighbours

    def accept(self, world_T_cam: np.ndarray, depth_hw: np.ndarray) -> None:
        """Make the frame at world_T_cam the last keyframe, its depth_hw (metres, 0 = none) the scene depth."""
        self.last_keyframe_T = np.asarray(world_T_cam)
        self.scene_depth_m = scene_depth_m(depth_hw, self.scene_depth_m)

    def estimate(self, frame: PosedFrame, neighbours: list[PosedFrame]) -> tuple[DepthEstimate, np.ndarray]:
        """The raw estimate of a keyframe from its neighbours and its consistent depth_hw; the frame
        becomes the last keyframe. Raises InputError when the estimator refuses the frame."""
        estimate = self.estimator(frame, neighbours)
        self.accept(frame.world_T_cam, estimate.depth_hw)
        depth_hw = estimate.depth_hw if self.consistency is None else \
            self.consistency.filter(estimate.depth_hw, estimate.intrinsics.K_33, frame.world_T_cam)
        return estimate, depth_hw

    def process(self, frame: PosedFrame, keyframe: bool | None = None) -> StereoResult:
        """One frame of the stream (`select` then, for a keyframe with neighbours, `estimate`)."""
        neighbours = self.select(frame, keyframe)
        if neighbours is None:
            return StereoResult(StereoStatus.NOT_KEYFRAME)
        if not neighbours:
            return StereoResult(StereoStatus.NO_NEIGHBOURS, message=(
                'no stored frame within the neighbour limits has enough parallax for a scene '
                f'{self.scene_depth_m:.1f} m away'))
        try:
            estimate, depth_hw = self.estimate(frame, neighbours)
        except InputError as err:
            return StereoResult(StereoStatus.FAILED, neighbours=len(neighbours),
                                message=f'multi-view stereo failed: {err}')
        return StereoResult(StereoStatus.DEPTH, depth_hw, estimate, len(neighbours))
