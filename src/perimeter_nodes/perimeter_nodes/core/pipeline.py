"""The stages chained in one process, for offline use, benchmarks and tests: bag -> posed
frames -> labels -> TSDF -> wall points -> perimeter. The node graph runs the same core calls,
one stage per node."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from .fusion.tsdf import TsdfConfig, TsdfFuser
from .io import messages
from .io.bag import BagReader
from .perimeter.estimator import PerimeterConfig, estimate_perimeter
from .segmentation.geometric import GeometricSegConfig, GeometricSegmenter
from .sync import StampMatcher
from .types import LABEL_WALL, PerimeterEstimate, PosedFrame

IMAGE_TOPICS = ('/camera/image_raw', '/camera/image_raw/compressed')


def frames_from_bag(path: str | Path, use_depth: bool = True, tolerance_ns: int = 20_000_000,
                    labels_topic: str | None = None) -> Iterator[PosedFrame]:
    """Posed frames of a contract bag, matched by header stamp (bad messages skipped).

    labels_topic: also attach labels from this topic (e.g. '/groundtruth/labels')."""
    reader = BagReader(path)
    topics = reader.topics
    image_topic = next((t for t in IMAGE_TOPICS if t in topics), IMAGE_TOPICS[0])
    streams = ['image', 'pose'] + (['depth'] if use_depth and '/camera/depth/image_raw' in topics else []) + \
        (['labels'] if labels_topic else [])
    matcher = StampMatcher(tuple(streams), tolerance_ns)
    by_topic = {image_topic: 'image', '/camera/pose': 'pose', '/camera/depth/image_raw': 'depth',
                '/camera/camera_info': 'info'}
    if labels_topic:
        by_topic[labels_topic] = 'labels'
    intrinsics = None
    decode = {'pose': messages.pose_to_matrix, 'depth': messages.image_to_depth, 'labels': messages.image_to_labels,
              'image': messages.compressed_to_rgb if image_topic.endswith('compressed') else messages.image_to_rgb}
    for msg in reader.messages([t for t, s in by_topic.items() if s in streams or s == 'info']):
        stream = by_topic[msg.topic]
        try:
            decoded = messages.deserialize(msg.raw, msg.msgtype)
            if stream == 'info':
                intrinsics = messages.camera_info_to_intrinsics(decoded)
                continue
            payload = decode[stream](decoded)
        except Exception:  # noqa: BLE001 -- any undecodable message is skipped, as the nodes do
            continue
        matched, _ = matcher.add(stream, messages.stamp_to_ns(decoded.header.stamp), payload)
        for m in matched:
            if intrinsics is None:
                continue
            yield PosedFrame(m.stamp_ns, m.items['image'], intrinsics, m.items['pose'], m.items.get('depth'),
                             m.items.get('labels'))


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
