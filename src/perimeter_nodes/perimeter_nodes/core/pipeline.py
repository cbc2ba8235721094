"""The stages chained in one process, for offline use, benchmarks and tests: posed frames (e.g.
`core.io.contract.read_frames(bag)`) -> labels -> TSDF -> wall points -> perimeter. The node
graph runs the same core calls, one stage per node."""
from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np

from .fusion.tsdf import TsdfConfig, TsdfFuser
from .perimeter.estimator import PerimeterConfig, estimate_perimeter
from .segmentation.geometric import GeometricSegConfig, GeometricSegmenter
from .types import LABEL_WALL, PerimeterEstimate, PosedFrame

@dataclass
class RgbdPipeline:
    """Geometric labels + wall-masked TSDF fusion + perimeter estimation of RGB-D frames."""

    seg_config: GeometricSegConfig = field(default_factory=GeometricSegConfig)
    tsdf_config: TsdfConfig = field(default_factory=TsdfConfig)
    perimeter_config: PerimeterConfig = field(default_factory=PerimeterConfig)

    def __post_init__(self) -> None:
        self.segmenter = GeometricSegmenter(self.seg_config)
        self.fuser = TsdfFuser(self.tsdf_config)

    def add(self, frame: PosedFrame) -> np.ndarray:
        """Label and fuse one frame with depth; returns its labels_hw."""
        labels = self.segmenter.segment(frame.depth_hw, frame.intrinsics.K_33, frame.world_T_cam)
        self.fuser.integrate(frame.depth_hw, frame.intrinsics, frame.world_T_cam, labels == LABEL_WALL)
        return labels

    def estimate(self) -> PerimeterEstimate:
        return estimate_perimeter(self.fuser.wall_points(), self.perimeter_config)
