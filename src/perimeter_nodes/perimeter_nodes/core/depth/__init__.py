"""Multi-view-stereo depth stage of the ROS-free core.

- `keyframes`: motion-selected store of past frames and stereo-neighbour choice by parallax at the scene
  depth (`KeyframeStore`, `NeighbourConfig`).
- `cost_volume`: plane-sweep absolute-difference cost volume (`build_cost_volume`, `inverse_depth_planes`).
- `classical`: weight-free depth + confidence from the cost volume (`estimate_depth_classical`).
- `consistency`: keeps only the depths that a recent keyframe's depth map confirms (`ConsistencyFilter`).
- `evaluation`: Rel / RMSE / kept fraction against reference depth.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial

from ..errors import ConfigError
from ..types import PosedFrame
from .classical import ClassicalConfig, DepthEstimate, estimate_depth_classical

DepthEstimator = Callable[[PosedFrame, Sequence[PosedFrame]], DepthEstimate]
METHODS = ('classical',)


def make_depth_estimator(method: str = 'classical', config: ClassicalConfig | None = None) -> DepthEstimator:
    """A callable `(ref, neighbours) -> DepthEstimate` for the named method.

    Args:
        method: 'classical' (no weights); a learned method will be added here.
        config: the method's configuration; its defaults when None.

    Raises:
        ConfigError: unknown method or a config of the wrong type.
    """
    if method == 'classical':
        config = ClassicalConfig() if config is None else config
        if not isinstance(config, ClassicalConfig):
            raise ConfigError(f"method 'classical' takes a ClassicalConfig, got {type(config).__name__}")
        return partial(estimate_depth_classical, intrinsics=None, config=config)
    raise ConfigError(f'unknown depth method {method!r}: use one of {", ".join(METHODS)}')


__all__ = ['ClassicalConfig', 'DepthEstimate', 'DepthEstimator', 'METHODS', 'estimate_depth_classical',
           'make_depth_estimator']
