"""Multi-view-stereo depth stage of the ROS-free core.

- `keyframes`: motion-selected store of past frames and stereo-neighbour choice by parallax at the scene
  depth (`NeighbourStore`, `NeighbourConfig`).
- `cost_volume`: plane-sweep absolute-difference cost volume (`build_cost_volume`, `inverse_depth_planes`).
- `classical`: weight-free depth + confidence from the cost volume (`estimate_depth_classical`).
- `network`: the MVDepthNet-style network on the reference image + cost volume (`estimate_depth_network`);
  `network_data` / `network_training` make its synthetic training set and train it, `weights` loads it.
- `consistency`: keeps only the depths that a recent keyframe's depth map confirms (`ConsistencyFilter`).
- `evaluation`: Rel / RMSE / kept fraction against reference depth.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial

from ..errors import ConfigError
from ..types import PosedFrame
from .classical import ClassicalConfig, DepthEstimate, estimate_depth_classical
from .network import NetworkDepthConfig, estimate_depth_network

DEFAULT_DEPTH_MODEL = 'mvdepthnet'

DepthEstimator = Callable[[PosedFrame, Sequence[PosedFrame]], DepthEstimate]
METHODS = ('network', 'classical')


def make_depth_estimator(method: str = 'classical', config: ClassicalConfig | NetworkDepthConfig | None = None,
                         model_name: str = DEFAULT_DEPTH_MODEL) -> DepthEstimator:
    """A callable `(ref, neighbours) -> DepthEstimate` for the named method.

    Args:
        method: 'classical' (no weights) or 'network' (loads `models/<model_name>.pt`).
        config: the method's configuration (ClassicalConfig / NetworkDepthConfig); its defaults when None.

    Raises:
        ConfigError: unknown method or a config of the wrong type.
        ModelError: method 'network' and the weights are missing or corrupt.
    """
    expected = {'classical': ClassicalConfig, 'network': NetworkDepthConfig}.get(method)
    if expected is not None:
        config = expected() if config is None else config
        if not isinstance(config, expected):
            raise ConfigError(f'method {method!r} takes a {expected.__name__}, got {type(config).__name__}')
    if method == 'classical':
        return partial(estimate_depth_classical, intrinsics=None, config=config)
    if method == 'network':
        from .weights import load_depth_model
        return partial(estimate_depth_network, model=load_depth_model(model_name), intrinsics=None, config=config)
    raise ConfigError(f'unknown depth method {method!r}: use one of {", ".join(METHODS)}')


__all__ = ['ClassicalConfig', 'DEFAULT_DEPTH_MODEL', 'DepthEstimate', 'DepthEstimator', 'METHODS',
           'NetworkDepthConfig', 'estimate_depth_classical', 'estimate_depth_network', 'make_depth_estimator']
