"""Telling a correction of the map frame (a relocalisation, a loop closure) from fast camera motion.

A pose stream alone cannot tell them apart: a head turning at 600 deg/s and a localiser that
re-expresses the camera in a corrected map frame both move the pose a lot between two frames. The
wrong answer costs the whole map (every stored keyframe moved by metres), so the pose only raises
a suspicion, and the depth decides:

1. Suspicion: the pose moved more than `translation_m` or turned more than `rotation_deg` between
   two frames at most `window_s` apart, beyond what the camera's recent speed explains.
2. The view went on: a correction changes the reported pose, not what the camera sees, so the
   frame's depth must agree with the previous frame's depth after the motion the camera was making
   (standing still, or its last motion at constant velocity, whichever agrees better) clearly
   better than after the reported motion. A real fast turn or walk changes the view as reported.
3. The map agrees: the frame's wall points, placed with the corrected pose, must lie on the fused
   walls (ICP-refined, `map_tolerance_m`) clearly better than with the reported pose. When the
   frame sees no mapped wall, later frames (within `verify_window_s`) decide; none decides: no
   correction.

A correction is applied only when both say so; any doubt keeps the map as it is (a missed
correction leaves doubled walls where the two frames overlap; a wrong one would move all of them).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from ..config import setting
from ..errors import ConfigError
from ..geometry import pixels_to_camera
from ..types import Intrinsics

VIEW_BLOCK_PX = 16                     # depth is compared in blocks of this many pixels
MIN_VIEW_BLOCKS = 12                   # fewer comparable blocks than this: the view test is undecided
MIN_MAP_POINTS = 100                   # fewer frame wall points than this: the map test is undecided
MAX_FRAME_POINTS = 3000
ICP_MAX_DISTANCE_M = 0.2              # the corrected pose is refined by ICP within this
MAX_ICP_TURN_DEG = 8.0                # ... and this (further: a slide into another fit, not a refinement)


@dataclass(frozen=True)
class PoseJumpConfig:
    """Suspicion: a pose moving more than translation_m (metres) or rotation_deg (degrees) between
    two frames at most window_s (seconds of stream time) apart, beyond speed_factor times the motion
    the camera's recent speeds (m/s, deg/s) predict over the gap.

    Verification (module docstring): view_tolerance, the relative depth difference of two agreeing
    depth blocks; min_view_agreement, the share of blocks that must agree with the camera standing
    still; map_tolerance_m, the distance of a wall point that lies on the map; min_map_fitness, the
    share of the frame's wall points that must; margin, by how much the corrected pose must beat the
    reported one in both tests; verify_window_s, how long later frames may still decide.
    enabled: false never corrects."""

    translation_m: float = setting(0.25,
                                   'a pose moving more than this between two frames is checked for a map '
                                   'correction (m)',
                                   (0.01, 100.0), name='pose_jump_translation_m')
    rotation_deg: float = setting(10.0,
                                  '... or turning more than this (deg)', (0.1, 180.0), name='pose_jump_rotation_deg')
    window_s: float = setting(0.5, '... within this much stream time (s)', (0.001, 10.0), name='pose_jump_window_s')
    speed_factor: float = setting(1.0,
                                  'the thresholds grow to this times the motion the recent camera speed predicts '
                                  'over the gap',
                                  (0.0, 100.0), name='pose_jump_speed_factor')
    view_tolerance: float = 0.1
    min_view_agreement: float = 0.6
    map_tolerance_m: float = 0.08
    min_map_fitness: float = 0.5
    margin: float = 0.25
    verify_window_s: float = setting(2.0,
                                     'a suspected correction the map cannot confirm within this much stream time '
                                     'is dropped (s)',
                                     (0.0, 60.0), name='pose_jump_verify_window_s')
    enabled: bool = setting(True,
                            'apply verified map-frame corrections (move the keyframes, rebuild the TSDF)',
                            name='pose_jump_rebuild')

    def __post_init__(self) -> None:
        if not (self.translation_m > 0 and self.rotation_deg > 0 and self.window_s > 0 and self.speed_factor >= 0):
            raise ConfigError(f'pose jump thresholds must be positive: translation_m={self.translation_m}, '
                              f'rotation_deg={self.rotation_deg}, window_s={self.window_s}, '
                              f'speed_factor={self.speed_factor} (>= 0)')
        for name in ('view_tolerance', 'min_view_agreement', 'min_map_fitness', 'margin'):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f'pose jump {name} must be in (0, 1], got {getattr(self, name)}')
        if not (self.map_tolerance_m > 0 and self.verify_window_s >= 0):
            raise ConfigError(f'pose jump map_tolerance_m ({self.map_tolerance_m}) must be > 0 and '
                              f'verify_window_s ({self.verify_window_s}) >= 0')


def pose_distances(poses_k44: np.ndarray, world_T_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-centre distances (metres) and rotation angles (degrees) from each of k poses."""
    translation_k = np.linalg.norm(poses_k44[:, :3, 3] - world_T_cam[:3, 3], axis=1)
    trace_k = np.einsum('kij,ij->k', poses_k44[:, :3, :3], world_T_cam[:3, :3])
    return translation_k, np.degrees(np.arccos(np.clip((trace_k - 1.0) / 2.0, -1.0, 1.0)))


def suspected_jump(prev_stamp_ns: int, prev_world_T_cam: np.ndarray, stamp_ns: int, world_T_cam: np.ndarray,
                   config: PoseJumpConfig, recent_speed: tuple[float, float] = (0.0, 0.0)) -> np.ndarray | None:
    """The map-frame correction new_T_old (4x4) that the pose alone suggests (the camera stood
    still, the map frame moved: new_T_old = pose(new) pose(previous)^-1), else None.

    recent_speed: the camera's recent (m/s, deg/s), see PoseJumpConfig. Frames further apart than
    config.window_s (or out of order) are never a jump: the camera may have moved that much."""
    gap_s = (stamp_ns - prev_stamp_ns) * 1e-9
    if not config.enabled or not 0 < gap_s <= config.window_s:
        return None
    translation_k, rotation_k = pose_distances(prev_world_T_cam[None], world_T_cam)
    if translation_k[0] <= max(config.translation_m, config.speed_factor * recent_speed[0] * gap_s) and \
            rotation_k[0] <= max(config.rotation_deg, config.speed_factor * recent_speed[1] * gap_s):
        return None
    return world_T_cam @ np.linalg.inv(prev_world_T_cam)


@dataclass(frozen=True)
class View:
    """What the view test keeps of a frame: its depth in blocks of VIEW_BLOCK_PX (metres, 0 = none),
    their intrinsics, and the pose the frame was reported with."""

    stamp_ns: int
    depth_bh_bw: np.ndarray
    intrinsics: Intrinsics
    world_T_cam: np.ndarray

    @classmethod
    def of(cls, stamp_ns: int, depth_hw: np.ndarray, intrinsics: Intrinsics, world_T_cam: np.ndarray) -> 'View':
        b = VIEW_BLOCK_PX
        h, w = (depth_hw.shape[0] // b) * b, (depth_hw.shape[1] // b) * b
        blocks = depth_hw[:h, :w].reshape(h // b, b, w // b, b)
        valid = blocks > 0
        count = valid.sum(axis=(1, 3))
        mean = np.where(count > b * b // 2, blocks.sum(axis=(1, 3)) / np.maximum(count, 1), 0.0)
        block_intrinsics = Intrinsics(intrinsics.fx / b, intrinsics.fy / b, (intrinsics.cx + 0.5) / b - 0.5,
                                      (intrinsics.cy + 0.5) / b - 0.5, w // b, h // b)
        return cls(int(stamp_ns), mean.astype(np.float32), block_intrinsics, np.asarray(world_T_cam, np.float64))


def view_agreement(view: View, other: View, other_T_view: np.ndarray, tolerance: float) -> tuple[float, int]:
    """The share of `view`'s depth blocks that, moved by other_T_view (4x4) into `other`'s camera,
    land on a block of `other` whose depth agrees within `tolerance` (relative), and how many landed
    on a block with depth."""
    rows, cols = np.nonzero(view.depth_bh_bw > 0)
    points_n3 = pixels_to_camera(cols, rows, view.depth_bh_bw[rows, cols], view.intrinsics)
    moved_n3 = points_n3 @ other_T_view[:3, :3].T + other_T_view[:3, 3]
    front = moved_n3[:, 2] > 0.05
    moved_n3 = moved_n3[front]
    Ko = other.intrinsics
    u = np.round(moved_n3[:, 0] / moved_n3[:, 2] * Ko.fx + Ko.cx).astype(np.int64)
    v = np.round(moved_n3[:, 1] / moved_n3[:, 2] * Ko.fy + Ko.cy).astype(np.int64)
    inside = (u >= 0) & (u < Ko.width) & (v >= 0) & (v < Ko.height)
    target = np.zeros(len(u))
    target[inside] = other.depth_bh_bw[v[inside], u[inside]]
    landed = target > 0
    n = int(landed.sum())
    if n == 0:
        return 0.0, 0
    agree = np.abs(moved_n3[landed, 2] - target[landed]) <= tolerance * target[landed]
    return float(agree.sum()) / n, n


def frame_points(depth_hw: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(n, 3) camera-frame points of the depth (metres, 0 = none), at most MAX_FRAME_POINTS, evenly
    subsampled."""
    rows, cols = np.nonzero(depth_hw > 0)
    step = max(1, len(rows) // MAX_FRAME_POINTS)
    rows, cols = rows[::step], cols[::step]
    return pixels_to_camera(cols, rows, depth_hw[rows, cols], intrinsics)


class MapCheck:
    """The fused walls as they stood when a correction was suspected, for the map test."""

    def __init__(self, map_points_n3: np.ndarray, voxel_m: float):
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(map_points_n3, np.float64)))
        self.cloud = cloud.voxel_down_sample(voxel_m) if len(map_points_n3) else cloud

    def fitness(self, points_cam_n3: np.ndarray, world_T_cam: np.ndarray, tolerance_m: float,
                refine: bool = False) -> tuple[float, np.ndarray]:
        """(share of the points within tolerance_m of the map, world_T_cam or with `refine` its
        ICP refinement). The reported pose is scored as it is: refining it would let ICP find the
        correction itself."""
        if len(self.cloud.points) == 0 or len(points_cam_n3) < MIN_MAP_POINTS:
            return 0.0, world_T_cam
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_cam_n3))
        if refine:
            world_T_cam = np.asarray(o3d.pipelines.registration.registration_icp(
                source, self.cloud, ICP_MAX_DISTANCE_M, world_T_cam,
                o3d.pipelines.registration.TransformationEstimationPointToPoint(),
                o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=20)).transformation)
        fit = o3d.pipelines.registration.evaluate_registration(source, self.cloud, tolerance_m, world_T_cam)
        return float(fit.fitness), world_T_cam


@dataclass
class Pending:
    """A suspected correction that passed the view test, waiting for the map to decide."""

    new_T_old: np.ndarray
    since_ns: int                  # the frame that raised it: keyframes stored before it are in the old frame
    check: MapCheck


class JumpDecision:
    """Whether to correct: `observe` each frame; it returns the correction to apply and the stamp
    before which stored keyframes are in the old frame, or None. Counters: suspected, rejected_view
    (the view changed as the pose said), rejected_map, expired (no frame decided), accepted."""

    def __init__(self, config: PoseJumpConfig, voxel_m: float):
        self.config = config
        self.voxel_m = voxel_m
        self.counts = dict.fromkeys(('suspected', 'rejected_view', 'rejected_map', 'expired', 'accepted'), 0)
        self.reset()

    def reset(self) -> None:
        self.last_view: View | None = None
        self.speed = (0.0, 0.0)      # recent camera speed (m/s, deg/s)
        self.motion: tuple[float, np.ndarray] | None = None   # the last camera motion: (gap_s, prev_T_cam)
        self.pending: Pending | None = None

    def observe(self, view: View, frame_wall_points: Callable[[], np.ndarray],
                map_points: Callable[[], np.ndarray]) -> tuple[np.ndarray, int] | None:
        """view: this frame (View.of its depth); frame_wall_points: its wall points (n, 3) in the
        camera frame; map_points: the fused wall points (m, 3) in `map` before this frame (both
        callables, called only while a correction is suspected)."""
        c = self.config
        prev, self.last_view = self.last_view, view
        if self.pending is not None and (view.stamp_ns - self.pending.since_ns) * 1e-9 > c.verify_window_s:
            self.pending = None
            self.counts['expired'] += 1
        if prev is None:
            return None
        if suspected_jump(prev.stamp_ns, prev.world_T_cam, view.stamp_ns, view.world_T_cam, c, self.speed) is None:
            self._update_motion(prev, view)
        else:
            self.counts['suspected'] += 1
            predicted_44 = self._view_went_on(prev, view)
            if predicted_44 is None:
                self.counts['rejected_view'] += 1
                self._update_motion(prev, view)     # it was motion: a fast camera
            else:
                points = map_points()
                if len(points) == 0:
                    return None                     # nothing fused yet: nothing to correct
                # the camera moved as it was moving; the map frame moved by the rest
                new_T_old = view.world_T_cam @ np.linalg.inv(prev.world_T_cam @ predicted_44)
                self.pending = Pending(new_T_old, view.stamp_ns, MapCheck(points, self.voxel_m))
        if self.pending is None:
            return None
        return self._map_decides(view, frame_wall_points())

    def _constant_velocity(self, prev: View, view: View) -> np.ndarray | None:
        """prev_T_cam (4x4) of this frame if the camera went on as it last moved, or None."""
        if self.motion is None:
            return None
        gap_s, last_44 = self.motion
        ratio = (view.stamp_ns - prev.stamp_ns) * 1e-9 / gap_s
        predicted_44 = np.eye(4)
        predicted_44[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(last_44[:3, :3]).as_rotvec() * ratio
                                                    ).as_matrix()
        predicted_44[:3, 3] = last_44[:3, 3] * ratio
        return predicted_44

    def _view_went_on(self, prev: View, view: View) -> np.ndarray | None:
        """The view test: prev_T_cam (4x4) of the camera standing still or going on as it last moved,
        whichever the depth agrees with best, when it agrees with the previous frame's after it
        clearly better than after the reported motion; else None."""
        c = self.config
        best, best_44 = 0.0, None
        for motion_44 in (np.eye(4), self._constant_velocity(prev, view)):
            if motion_44 is not None:
                agreement, n = view_agreement(view, prev, motion_44, c.view_tolerance)
                if n >= MIN_VIEW_BLOCKS and agreement > best:
                    best, best_44 = agreement, motion_44
        moved, n_moved = view_agreement(view, prev, np.linalg.inv(prev.world_T_cam) @ view.world_T_cam,
                                        c.view_tolerance)
        if n_moved < MIN_VIEW_BLOCKS:
            moved = 0.0                              # the reported motion leaves no overlap to compare
        return best_44 if best >= c.min_view_agreement and best >= moved + c.margin else None

    def _map_decides(self, view: View, points_cam_n3: np.ndarray) -> tuple[np.ndarray, int] | None:
        c, pending = self.config, self.pending
        reported, _ = pending.check.fitness(points_cam_n3, view.world_T_cam, c.map_tolerance_m)
        guess_T_cam = np.linalg.inv(pending.new_T_old) @ view.world_T_cam
        corrected, old_T_cam = pending.check.fitness(points_cam_n3, guess_T_cam, c.map_tolerance_m, refine=True)
        if max(reported, corrected) < c.min_map_fitness:
            return None                              # sees no mapped wall: a later frame decides
        self.pending = None
        new_T_old = view.world_T_cam @ np.linalg.inv(old_T_cam)
        translation_k, rotation_k = pose_distances(old_T_cam[None], view.world_T_cam)
        still_a_jump = translation_k[0] > c.translation_m or rotation_k[0] > c.rotation_deg
        refined_k, turned_k = pose_distances(old_T_cam[None], guess_T_cam)
        kept_near = refined_k[0] <= ICP_MAX_DISTANCE_M and turned_k[0] <= MAX_ICP_TURN_DEG
        if corrected < reported + c.margin or not still_a_jump or not kept_near:
            self.counts['rejected_map'] += 1
            return None
        self.counts['accepted'] += 1
        return new_T_old, pending.since_ns

    def _update_motion(self, prev: View, view: View) -> None:
        """The last motion, and a slowly decaying maximum of the speeds between consecutive frames."""
        gap_s = (view.stamp_ns - prev.stamp_ns) * 1e-9
        if not 0 < gap_s <= self.config.window_s:
            self.motion = None
            return
        self.motion = (gap_s, np.linalg.inv(prev.world_T_cam) @ view.world_T_cam)
        translation_k, rotation_k = pose_distances(prev.world_T_cam[None], view.world_T_cam)
        decay = 0.5 ** gap_s                # halves per second of stream time
        self.speed = (max(decay * self.speed[0], float(translation_k[0]) / gap_s),
                      max(decay * self.speed[1], float(rotation_k[0]) / gap_s))
