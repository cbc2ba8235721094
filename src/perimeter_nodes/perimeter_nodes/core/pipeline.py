"""The stages chained in one process, for offline use, benchmarks and tests: posed frames (e.g.
`core.io.contract.read_frames(bag)`) -> labels -> TSDF -> wall points -> perimeter. The node
graph runs the same core calls, one stage per node."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
from .fusion.tsdf import TsdfConfig, TsdfFuser
from .perimeter.estimator import PerimeterConfig, estimate_perimeter
from .segmentation.geometric import GeometricSegConfig, GeometricSegmenter
from .types import LABEL_WALL, PerimeterEstimate, PosedFrame

SEGMENTERS = ('geometric', 'gated', 'none')


@dataclass
class RgbdPipeline:
    """Labels + wall-masked TSDF fusion + perimeter estimation of RGB-D frames.

    segmenter: 'geometric' (depth normals and gravity, as wall_seg's default), 'gated' (the PSPNet of
    models/<model_name>.pt gated by that geometry) or 'none' (every depth pixel is fused: the paper's
    "without segmentation" ablation).
    """

    seg_config: GeometricSegConfig = field(default_factory=GeometricSegConfig)
    tsdf_config: TsdfConfig = field(default_factory=TsdfConfig)
    perimeter_config: PerimeterConfig = field(default_factory=PerimeterConfig)
    segmenter: str = 'geometric'
    model_name: str = 'pspnet_r18'

    def __post_init__(self) -> None:
        if self.segmenter not in SEGMENTERS:
            raise ConfigError(f'unknown segmenter {self.segmenter!r}: use one of {", ".join(SEGMENTERS)}')
        self.geometric = GeometricSegmenter(self.seg_config)
        self.network = None
        if self.segmenter == 'gated':
            from .segmentation.network import NetworkSegmenter
            from .segmentation.weights import load_segmentation_model
            self.network = NetworkSegmenter(load_segmentation_model(self.model_name), geometric=self.geometric)
        self.fuser = TsdfFuser(self.tsdf_config)
        self.viewpoints: list[np.ndarray] = []     # camera centres (3,) of the fused frames, `map`

    def add(self, frame: PosedFrame) -> np.ndarray:
        """Label and fuse one frame with depth; returns its labels_hw (all wall for segmenter 'none')."""
        if self.segmenter == 'none':
            labels = np.full(frame.depth_hw.shape, LABEL_WALL, np.uint8)
        elif self.network is not None:
            labels = self.network.segment(frame.rgb_hw3, frame.depth_hw, frame.intrinsics.K_33, frame.world_T_cam)
        else:
            labels = self.geometric.segment(frame.depth_hw, frame.intrinsics.K_33, frame.world_T_cam)
        if self.fuser.integrate(frame.depth_hw, frame.intrinsics, frame.world_T_cam, labels == LABEL_WALL):
            self.viewpoints.append(np.asarray(frame.world_T_cam)[:3, 3])
        return labels

    def estimate(self) -> PerimeterEstimate:
        viewpoints_n2 = np.array(self.viewpoints)[:, :2] if self.viewpoints else None
        return estimate_perimeter(self.fuser.wall_points(), self.perimeter_config, viewpoints_n2=viewpoints_n2)
