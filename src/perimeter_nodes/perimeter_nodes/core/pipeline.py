"""The pipeline: posed frames in (RGB-D, or RGB alone), the room's perimeter out, in one process.

    depth      sensor depth at the fusion resolution, or multi-view stereo of keyframes
               (core.depth.sensor, core.depth.stereo.StereoDepth)
    labels     floor / wall / ceiling / other (core.segmentation.labeller.Labeller)
    fusion     wall TSDF and, without camera depth, floor scans (core.fusion.wall_fusion.WallFusion)
    perimeter  culling, walls, lines, polygon (core.perimeter.estimator.estimate_perimeter)
    rooms      rooms, doors, windows and passages of the wall cloud (core.rooms.segmentation.find_rooms)

Each stage is made once, when first used (a command that only scores depth never loads the
segmentation network). The node graph runs the same stage objects, one stage per node
(mvs_depth, wall_seg, tsdf_fuser, perimeter_estimator); the offline commands, the benchmarks and
the tests run them through this class.
"""
from __future__ import annotations

import dataclasses
import time
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property
from pathlib import Path

import numpy as np

from .depth.sensor import DEFAULT_FUSION_WIDTH_PX, at_fusion_resolution
from .depth.stereo import StereoConfig, StereoDepth, StereoResult, StereoStatus
from .errors import ConfigError
from .fusion.wall_fusion import FusionConfig, WallFusion
from .perimeter.estimator import PerimeterConfig, estimate_perimeter, split_viewpoints
from .rooms.layout import RoomLayout
from .rooms.segmentation import RoomsConfig, find_rooms
from .segmentation.labeller import LABELLER_INPUTS, Labeller, LabellerConfig
from .types import PerimeterEstimate, PosedFrame

DEPTH_SOURCES = ('auto', 'sensor', 'mvs')


class FrameOutcome(StrEnum):
    """What became of one frame given to `Pipeline.add`."""

    FUSED = 'fused'             # its walls reached the map (TSDF or floor scan)
    NO_WALLS = 'no_walls'       # labelled and fused, but no wall pixel had depth
    WAITING = 'waiting'         # a floor scan kept until the floor height is known
    NO_LABELS = 'no_labels'     # RGB-only without the network: only stereo keyframes are labelled


@dataclass(frozen=True)
class PipelineConfig:
    """depth_source: 'auto' (a frame's own depth when the stream has it, else stereo), 'sensor',
    'mvs'; fusion_width_px: width at which labels and depth are fused (the colour image's aspect)."""

    depth_source: str = 'auto'
    fusion_width_px: int = DEFAULT_FUSION_WIDTH_PX
    stereo: StereoConfig = field(default_factory=StereoConfig)
    labeller: LabellerConfig = field(default_factory=LabellerConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    perimeter: PerimeterConfig = field(default_factory=PerimeterConfig)
    rooms: RoomsConfig = field(default_factory=RoomsConfig)

    def __post_init__(self) -> None:
        if self.depth_source not in DEPTH_SOURCES:
            raise ConfigError(f'depth_source must be one of {", ".join(DEPTH_SOURCES)}, got {self.depth_source!r}')


@dataclass(frozen=True)
class FrameResult:
    """outcome; labels_hw: the frame's labels (None: NO_LABELS); depth_hw: the depth fused (None:
    none, e.g. an RGB-only frame that is not a keyframe); stereo: the stereo stage's status (RGB-only);
    layout_floor_hw: the empty room's floor the network saw (RGB-only, a network with a layout head)."""

    outcome: FrameOutcome
    labels_hw: np.ndarray | None = None
    depth_hw: np.ndarray | None = None
    stereo: StereoStatus | None = None
    layout_floor_hw: np.ndarray | None = None


class Pipeline:
    """The stages over one stream. camera_depth: whether the camera has depth of its own (None:
    decided by the first frame: its depth_hw given or None).

    Raises (when a stage is first used):
        ModelError: a network the config names cannot be loaded.
    """

    def __init__(self, config: PipelineConfig = PipelineConfig(), camera_depth: bool | None = None,
                 models_dir: Path | None = None) -> None:
        self.config = config
        self.models_dir = models_dir
        self.camera_depth = False if config.depth_source == 'mvs' else camera_depth
        self.fusion = WallFusion(config.fusion, camera_depth=bool(self.camera_depth))
        self.timings_ms: dict[str, list[float]] = defaultdict(list)     # stage -> ms of each call

    @contextmanager
    def _timed(self, stage: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings_ms[stage].append(1e3 * (time.perf_counter() - start))

    @cached_property
    def stereo(self) -> StereoDepth:
        return StereoDepth(self.config.stereo)

    @cached_property
    def labeller(self) -> Labeller:
        return Labeller(self.config.labeller, self.models_dir)

    def add(self, frame: PosedFrame) -> FrameResult:
        """Label and fuse one frame (stream order)."""
        if self.camera_depth is None:
            self.camera_depth = frame.depth_hw is not None or self.config.depth_source == 'sensor'
            self.fusion.camera_depth = self.camera_depth
        if self.camera_depth:
            if frame.depth_hw is None:
                raise ConfigError(f'frame at {frame.stamp_ns} ns has no depth but the stream is RGB-D '
                                  "(depth_source 'sensor', or its first frame had depth)")
            with self._timed('depth'):
                depth_hw = at_fusion_resolution(frame.depth_hw, frame.rgb_hw3.shape, self.config.fusion_width_px)
            return self._fuse(frame, depth_hw)
        with self._timed('depth'):
            stereo = self.stereo.process(PosedFrame(frame.stamp_ns, frame.rgb_hw3, frame.intrinsics,
                                                    frame.world_T_cam)) \
                if self.fusion.needs_stereo else StereoResult(StereoStatus.NOT_NEEDED)
        depth_hw = None if stereo.status is not StereoStatus.DEPTH else \
            at_fusion_resolution(stereo.depth_hw, frame.rgb_hw3.shape, self.config.fusion_width_px)
        labeller = self.labeller.labeller_for(camera_depth=False)
        if depth_hw is None and 'depth' in LABELLER_INPUTS[labeller]:
            return FrameResult(FrameOutcome.NO_LABELS, stereo=stereo.status)
        if depth_hw is not None:        # a keyframe: its stereo depth is fused like sensor depth
            result = self._fuse(frame, depth_hw)
            labels_hw, layout_floor_hw, outcome = result.labels_hw, result.layout_floor_hw, result.outcome
        else:
            with self._timed('labels'):
                labels_hw, layout_floor_hw = self.labeller.label_with_layout(labeller, frame.rgb_hw3, None, None,
                                                                             frame.world_T_cam)
            outcome = FrameOutcome.NO_WALLS
        if self.fusion.scans:
            K_33 = frame.intrinsics.scaled(labels_hw.shape[1], labels_hw.shape[0]).K_33
            with self._timed('floor_scan'):
                floor_known = self.fusion.fuse_scan(frame.stamp_ns, labels_hw, K_33, frame.world_T_cam, layout_floor_hw)
            outcome = FrameOutcome.FUSED if floor_known else FrameOutcome.WAITING
        return FrameResult(outcome, labels_hw, depth_hw, stereo.status, layout_floor_hw)

    def _fuse(self, frame: PosedFrame, depth_hw: np.ndarray) -> FrameResult:
        """Label a frame with depth at the fusion resolution and fuse its wall pixels."""
        intrinsics = frame.intrinsics.scaled(depth_hw.shape[1], depth_hw.shape[0])
        labeller = self.labeller.labeller_for(self.camera_depth)
        with self._timed('labels'):
            labels_hw, layout_floor_hw = self.labeller.label_with_layout(labeller, frame.rgb_hw3, depth_hw,
                                                                         intrinsics.K_33, frame.world_T_cam)
        with self._timed('fusion'):
            fused = self.fusion.fuse_depth(frame.stamp_ns, depth_hw, labels_hw, intrinsics, frame.world_T_cam)
        return FrameResult(FrameOutcome.FUSED if fused.pixels else FrameOutcome.NO_WALLS, labels_hw, depth_hw,
                           layout_floor_hw=layout_floor_hw)

    def estimate(self, rng: np.random.Generator | None = None) -> PerimeterEstimate:
        """The perimeter of what was fused so far. Raises InputError while there are too few walls."""
        with self._timed('wall_points'):
            viewpoints_n3 = self.fusion.viewpoints()
            points_n3, visible = self.fusion.wall_cloud(viewpoints_n3)
        with self._timed('perimeter'):
            return self.perimeter(points_n3, viewpoints_n3, rng, visible)

    def perimeter(self, points_n3: np.ndarray, viewpoints_n3: np.ndarray | None = None,
                  rng: np.random.Generator | None = None, visible: bool = False) -> PerimeterEstimate:
        """The perimeter stage alone: wall points (n, 3) in `map` and the camera centres (v, 3) that
        saw them to a closed polygon (`perimeter from-cloud`); visible: see estimate_perimeter."""
        viewpoints_n2, camera_z_m = split_viewpoints(viewpoints_n3)
        return estimate_perimeter(points_n3, self.config.perimeter, rng, viewpoints_n2, visible, camera_z_m)

    def fused_rooms(self, outline_n2: np.ndarray | None = None) -> RoomLayout:
        """The rooms of the walls fused so far: a scan's wall points (RoomsConfig.scan), above the
        fusion's floor height (the points' lowest where it is not known yet), inside the scan's
        perimeter `outline_n2` (estimate()'s polygon) where given."""
        floor_z_m, _ = self.fusion.floor_z()
        with self._timed('wall_points'):
            viewpoints_n3 = self.fusion.viewpoints()
            points_n3 = self.fusion.wall_points(viewpoints_n3)
        with self._timed('rooms'):
            return find_rooms(points_n3, dataclasses.replace(self.config.rooms, scan=True), floor_z_m,
                              viewpoints_n3[:, :2] if len(viewpoints_n3) else None, outline_n2)

    def rooms(self, points_n3: np.ndarray, floor_z_m: float | None = None, viewpoints_n2: np.ndarray | None = None,
              outline_n2: np.ndarray | None = None) -> RoomLayout:
        """The rooms stage alone: the rooms and openings of a wall cloud (n, 3) in `map`, from the
        floor (z = floor_z_m; None: the cloud's lowest points) to the ceiling, with the camera
        centres (v, 2) and the perimeter (k, 2) of the same cloud where known."""
        with self._timed('rooms'):
            return find_rooms(points_n3, self.config.rooms, floor_z_m, viewpoints_n2, outline_n2)

