"""The segmentation stage: floor/wall/ceiling/other labels of a posed frame.

Four labellers, each with the inputs it needs (`LABELLER_INPUTS`):
- `geometric`: depth normals and the gravity of the pose (no weights);
- `gated`: the PSPNet of models/ on the colour image at the depth's resolution, its wall
  probability gated by that geometry;
- `network`: the PSPNet on the colour image alone (an RGB-only camera: stereo depth comes for
  keyframes only, and none while the camera only turns);
- `all_wall`: every depth pixel is wall (the paper's "without segmentation" ablation).

`segmenter` chooses: `auto` (the network alone while the camera has no depth of its own, else
geometric), `geometric`, `gated` (with camera depth; the network alone without), `network`, or
`all_wall`. The wall_seg node, `perimeter seg-eval`, the benchmarks and `core.pipeline.Pipeline`
all label through this class.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..config import setting
from ..errors import ConfigError, InputError, ModelError
from ..types import LABEL_WALL
from .geometric import GeometricSegConfig, GeometricSegmenter

DEFAULT_SEGMENTATION_MODEL = 'pspnet_r18'
SEGMENTERS = ('auto', 'geometric', 'gated', 'network', 'all_wall')
# what each labeller matches by stamp
LABELLER_INPUTS = {'geometric': ('depth', 'pose'), 'gated': ('depth', 'pose', 'image'), 'network': ('image', 'pose'),
                   'all_wall': ('depth',)}


@dataclass(frozen=True)
class NetworkSegConfig:
    """input_wh: network input size (width, height); 256x192 costs 0.6 of 320x256 but the shipped
    network reads fewer and worse wall/floor contacts there (docs/benchmarks.md, "Wall
    segmentation"); wall_threshold: wall probability that makes a
    pixel wall without depth; geometric_wall_threshold / geometric_other_threshold: the same where
    the geometry says wall / neither wall, floor nor ceiling (with depth). The gating thresholds
    were chosen on the validation splits (synthetic validation rooms, real validation frames).
    layout_threshold: the layout output's probability that makes a pixel the empty room's floor
    (a network with a layout head)."""

    input_wh: tuple[int, int] = (320, 256)
    wall_threshold: float = 0.5
    geometric_wall_threshold: float = 0.2
    geometric_other_threshold: float = 0.5
    layout_threshold: float = 0.5

    def __post_init__(self) -> None:
        thresholds = (self.wall_threshold, self.geometric_wall_threshold, self.geometric_other_threshold,
                      self.layout_threshold)
        if min(self.input_wh) < 32 or not all(0.0 <= t <= 1.0 for t in thresholds):
            raise InputError(f'network segmentation config {self}: give an input size >= 32 px '
                             'and thresholds in [0, 1]')


@dataclass(frozen=True)
class LabellerConfig:
    """segmenter: see the module; model_name: models/<model_name>.pt for the network labellers;
    geometric: the geometric labeller's (and the gating's) settings; network: the network's input
    size and thresholds."""

    segmenter: str = setting('auto',
                             'auto (the network alone while the camera publishes no depth, else geometric), '
                             'geometric, gated (network gated by geometry with camera depth), network (the network '
                             'alone), all_wall (every depth pixel: the ablation)',
                             choices=SEGMENTERS)
    model_name: str = setting(DEFAULT_SEGMENTATION_MODEL, 'segmentation model in models/', runtime=True)
    geometric: GeometricSegConfig = field(default_factory=GeometricSegConfig)
    network: NetworkSegConfig = field(default_factory=NetworkSegConfig)

    def __post_init__(self) -> None:
        if self.segmenter not in SEGMENTERS:
            raise ConfigError(f'unknown segmenter {self.segmenter!r}: use one of {", ".join(SEGMENTERS)}')

    @property
    def uses_network(self) -> bool:
        return self.segmenter in ('auto', 'gated', 'network')


class Labeller:
    """The labellers of one stream (the geometric one keeps floor and ceiling heights between frames).

    strict: a network that cannot be loaded raises ModelError (offline commands); otherwise the
    labeller stays geometric and `fallback_reason` says why (the node reports it).
    """

    def __init__(self, config: LabellerConfig = LabellerConfig(), models_dir: Path | None = None,
                 strict: bool = True) -> None:
        self.config = config
        self.geometric = GeometricSegmenter(config.geometric)
        self.network = None
        self.fallback_reason: str | None = None
        if config.uses_network:
            from .network import NetworkSegmenter   # torch only when a network is used
            from .weights import load_segmentation_model
            try:
                self.network = NetworkSegmenter(load_segmentation_model(config.model_name, models_dir),
                                                config.network, geometric=self.geometric)
            except ModelError as err:
                if strict:
                    raise
                self.fallback_reason = str(err)

    def reset(self) -> None:
        """Forget the floor and ceiling heights (a new room or stream)."""
        self.geometric = GeometricSegmenter(self.config.geometric)
        if self.network is not None:
            self.network.geometric = self.geometric

    def labeller_for(self, camera_depth: bool) -> str:
        """The labeller in use for a camera with (True) or without its own depth."""
        mode = self.config.segmenter
        if mode in ('geometric', 'all_wall') or self.network is None:
            return 'geometric' if mode != 'all_wall' else mode
        if not camera_depth or mode == 'network':
            return 'network'
        return 'gated' if mode == 'gated' else 'geometric'

    def label(self, labeller: str, rgb_hw3: np.ndarray | None = None, depth_hw: np.ndarray | None = None,
              K_33: np.ndarray | None = None, world_T_cam: np.ndarray | None = None) -> np.ndarray:
        """(H, W) uint8 labels of one frame by the named labeller: at the depth's resolution when it
        takes depth (K_33 the depth grid's), else at the colour image's.

        Raises:
            InputError: an input the labeller needs is missing or malformed.
        """
        return self.label_with_layout(labeller, rgb_hw3, depth_hw, K_33, world_T_cam)[0]

    def label_with_layout(self, labeller: str, rgb_hw3: np.ndarray | None = None, depth_hw: np.ndarray | None = None,
                          K_33: np.ndarray | None = None,
                          world_T_cam: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(`label`'s labels, the empty room's floor (H, W) bool): the layout where the labeller is
        the network alone (the RGB-only path) and the network has a layout head, else None."""
        if labeller not in LABELLER_INPUTS:
            raise ConfigError(f'unknown labeller {labeller!r}: use one of {", ".join(LABELLER_INPUTS)}')
        if labeller in ('gated', 'network') and self.network is None:
            raise ConfigError(f'the {labeller} labeller needs the segmentation network, which is not loaded')
        given = {'image': rgb_hw3, 'depth': depth_hw, 'pose': world_T_cam}
        missing = [name for name in LABELLER_INPUTS[labeller] if given[name] is None]
        if labeller in ('geometric', 'gated') and K_33 is None:
            missing.append('K_33')
        if missing:
            raise InputError(f'the {labeller} labeller needs {", ".join(missing)}')
        if labeller == 'all_wall':
            return np.full(depth_hw.shape, LABEL_WALL, np.uint8), None
        if labeller == 'network':
            segmentation = self.network.segment_full(rgb_hw3)
            return segmentation.labels_hw, segmentation.layout_floor_hw
        if labeller == 'gated':
            if rgb_hw3.shape[:2] != depth_hw.shape:
                rgb_hw3 = cv2.resize(rgb_hw3, depth_hw.shape[::-1], interpolation=cv2.INTER_AREA)
            return self.network.segment(rgb_hw3, depth_hw, K_33, world_T_cam), None
        return self.geometric.segment(depth_hw, K_33, world_T_cam), None
