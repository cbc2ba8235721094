"""The fused wall map as state: a TSDF plus a bounded store of the keyframes it fused, so that the
TSDF can be rebuilt (after a load, or after a correction of the map frame), saved and loaded.

Keyframes keep the wall-masked depth that was fused (uint16 millimetres, PNG-compressed in
memory), the pose `world_T_cam` and the intrinsics. The live TSDF fuses the same millimetre depth,
so a rebuild from an unpruned store gives back exactly the live TSDF.

Memory stays bounded over long runs in one room: a new keyframe replaces the stored one whose pose
is nearly the same (within `replace_translation_m` and `replace_rotation_deg` of that slot's anchor,
the pose of the first keyframe stored in it, so that a slowly moving camera does not drag one slot
along its path), and beyond `max_keyframes` the oldest is dropped.

A correction of the map frame (a relocalisation or loop closure: the reported pose jumps while the
view stays) is told from fast camera motion by the depth (core/fusion/relocalisation.py); a
verified correction new_T_old is applied to every keyframe stored before it and the TSDF
re-integrated from them, instead of smearing the walls over two frames.
"""
from __future__ import annotations

import io
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d

from ..config import setting
from ..errors import ConfigError, InputError
from ..geometry import pixels_to_camera, spaced_viewpoints
from ..state import StateError, atomic_write_bytes, read_state_bytes
from ..types import Intrinsics
from .relocalisation import JumpDecision, PoseJumpConfig, View, frame_points, pose_distances
from .tsdf import TsdfConfig, TsdfFuser

STATE_FORMAT = 'perimeter-wall-map-1'


@dataclass(frozen=True)
class KeyframeStoreConfig:
    """max_keyframes: hard cap (oldest dropped beyond it: its walls are kept as points, and the TSDF
    is re-fused from the store once as many keyframes as the cap were dropped, so its memory
    follows the store's); replace_translation_m / replace_rotation_deg: a new keyframe within both
    of a stored one's pose replaces it (0 and 0: never replace); max_retired_points: the most
    points kept of the dropped keyframes' walls (coarser beyond)."""

    max_keyframes: int = setting(400, 'keyframes kept for rebuilds and saves (oldest dropped beyond)', (1, 100000))
    replace_translation_m: float = setting(0.05,
                                           'a keyframe this close to a stored one replaces it (m)', (0.0, 5.0),
                                           name='keyframe_replace_translation_m')
    replace_rotation_deg: float = setting(5.0,
                                          '... and turned at most this much (deg)', (0.0, 180.0),
                                          name='keyframe_replace_rotation_deg')
    max_retired_points: int = 300_000

    def __post_init__(self) -> None:
        if int(self.max_keyframes) < 1 or int(self.max_retired_points) < 1000:
            raise ConfigError(f'max_keyframes must be >= 1 and max_retired_points >= 1000, got '
                              f'{self.max_keyframes} and {self.max_retired_points}')
        if self.replace_translation_m < 0 or self.replace_rotation_deg < 0:
            raise ConfigError(f'replace_translation_m ({self.replace_translation_m}) and replace_rotation_deg '
                              f'({self.replace_rotation_deg}) must be >= 0')


@dataclass(frozen=True)
class Keyframe:
    """One fused frame: depth_png is the 16-bit PNG of the wall-masked depth in millimetres
    (0 = none); world_T_cam the 4x4 pose (camera -> map) it was fused with."""

    stamp_ns: int
    world_T_cam: np.ndarray
    intrinsics: Intrinsics
    depth_png: bytes

    @staticmethod
    def encode_depth_mm(depth_mm_hw: np.ndarray) -> bytes:
        ok, buf = cv2.imencode('.png', np.ascontiguousarray(depth_mm_hw, dtype=np.uint16))
        if not ok:
            raise InputError('OpenCV failed to encode a keyframe depth as 16-bit PNG')
        return buf.tobytes()

    def depth_hw(self) -> np.ndarray:
        """The fused depth as (H, W) float32 metres (0 = none)."""
        mm = cv2.imdecode(np.frombuffer(self.depth_png, np.uint8), cv2.IMREAD_UNCHANGED)
        if mm is None or mm.dtype != np.uint16 or mm.shape != (self.intrinsics.height, self.intrinsics.width):
            raise InputError(f'keyframe at {self.stamp_ns} ns has a corrupt depth image')
        return mm.astype(np.float32) * np.float32(0.001)


class KeyframeStore:
    """Keyframes in the order they were stored (oldest first), bounded as the config says, each in
    a slot anchored at the pose of the first keyframe stored there (`anchors_k44`).
    `replaced` and `evicted` count the keyframes given up so far."""

    def __init__(self, config: KeyframeStoreConfig = KeyframeStoreConfig()):
        self.config = config
        self.keyframes: list[Keyframe] = []
        self.anchors_k44 = np.zeros((0, 4, 4))
        self.replaced = 0
        self.evicted = 0
        self.evicted_keyframes: list[Keyframe] = []     # dropped beyond the cap, not yet taken by the map

    def set(self, keyframes: list[Keyframe]) -> None:
        """Hold exactly these keyframes (oldest first), each anchoring its own slot."""
        self.keyframes = list(keyframes)
        self.anchors_k44 = np.array([k.world_T_cam for k in self.keyframes], np.float64).reshape(-1, 4, 4)

    def __len__(self) -> int:
        return len(self.keyframes)

    @property
    def nbytes(self) -> int:
        """Compressed depth bytes held."""
        return sum(len(k.depth_png) for k in self.keyframes)

    def add(self, keyframe: Keyframe) -> str:
        """Store a keyframe; returns 'replaced' when it replaced the nearest stored one with nearly
        the same pose, else 'added' (the oldest dropped when the store is full)."""
        c = self.config
        anchor_44 = keyframe.world_T_cam
        if self.keyframes and (c.replace_translation_m > 0 or c.replace_rotation_deg > 0):
            translation_k, rotation_k = pose_distances(self.anchors_k44, keyframe.world_T_cam)
            near_k = np.flatnonzero((translation_k <= c.replace_translation_m) & (rotation_k <= c.replace_rotation_deg))
            if near_k.size:
                slot = int(near_k[np.argmin(translation_k[near_k])])
                anchor_44 = self.anchors_k44[slot]
                self._drop(slot)
                self._append(keyframe, anchor_44)
                self.replaced += 1
                return 'replaced'
        self._append(keyframe, anchor_44)
        while len(self.keyframes) > int(c.max_keyframes):
            self.evicted_keyframes.append(self.keyframes[0])
            self._drop(0)
            self.evicted += 1
        return 'added'

    def _append(self, keyframe: Keyframe, anchor_44: np.ndarray) -> None:
        self.keyframes.append(keyframe)
        self.anchors_k44 = np.concatenate([self.anchors_k44, anchor_44[None]])

    def _drop(self, i: int) -> None:
        del self.keyframes[i]
        self.anchors_k44 = np.delete(self.anchors_k44, i, axis=0)

    def correct(self, new_T_old: np.ndarray, before_stamp_ns: int | None = None) -> None:
        """Re-express keyframe poses in a corrected map frame: pose <- new_T_old @ pose, for every
        keyframe (before_stamp_ns None) or those stamped before before_stamp_ns."""
        moved_k = np.array([before_stamp_ns is None or k.stamp_ns < before_stamp_ns for k in self.keyframes], bool)
        self.keyframes = [Keyframe(k.stamp_ns, new_T_old @ k.world_T_cam, k.intrinsics, k.depth_png) if moved
                          else k for k, moved in zip(self.keyframes, moved_k)]
        self.anchors_k44[moved_k] = new_T_old @ self.anchors_k44[moved_k]

    def clear(self) -> None:
        self.set([])
        self.evicted_keyframes = []

    def take_evicted(self) -> list[Keyframe]:
        """The keyframes dropped beyond the cap since the last call."""
        evicted, self.evicted_keyframes = self.evicted_keyframes, []
        return evicted


class RetiredWalls:
    """The walls of keyframes the store gave up (`map` points, float32, voxel-downsampled) and
    where those keyframes were taken from (their camera centres, one per 0.1 m cell of the floor:
    `spaced_viewpoints`), so that a rebuild, a save and a load keep every wall the map holds and every
    place it was seen from (the room split tells a room entered from one looked into). At most
    max_points points: beyond it the voxel doubles (a coarser but complete record)."""

    def __init__(self, voxel_m: float, max_points: int):
        self.base_voxel_m = self.voxel_m = float(voxel_m)
        self.max_points = int(max_points)
        self.points_n3 = np.zeros((0, 3), np.float32)
        self.viewpoints_n3 = np.zeros((0, 3), np.float32)

    def add(self, points_n3: np.ndarray, viewpoints_n3: np.ndarray | None = None) -> None:
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
            np.vstack([self.points_n3, points_n3]).astype(np.float64)))
        down = cloud.voxel_down_sample(self.voxel_m)
        while len(down.points) > self.max_points:
            self.voxel_m *= 2.0
            down = cloud.voxel_down_sample(self.voxel_m)
        self.points_n3 = np.asarray(down.points, np.float32)
        if viewpoints_n3 is not None and len(viewpoints_n3):
            self.viewpoints_n3 = spaced_viewpoints(np.vstack([self.viewpoints_n3, viewpoints_n3]).astype(np.float32))

    def transform(self, new_T_old: np.ndarray) -> None:
        R, t = new_T_old[:3, :3].T.astype(np.float32), new_T_old[:3, 3].astype(np.float32)
        self.points_n3 = self.points_n3 @ R + t
        self.viewpoints_n3 = self.viewpoints_n3 @ R + t

    def clear(self) -> None:
        self.voxel_m = self.base_voxel_m
        self.points_n3 = np.zeros((0, 3), np.float32)
        self.viewpoints_n3 = np.zeros((0, 3), np.float32)


def _centres(keyframes: list[Keyframe]) -> np.ndarray:
    return np.array([k.world_T_cam[:3, 3] for k in keyframes], np.float64).reshape(-1, 3)


def keyframe_points(keyframe: Keyframe, stride_px: int = 2) -> np.ndarray:
    """(n, 3) `map` points of a keyframe's fused wall depth, every stride_px-th pixel."""
    depth_hw = keyframe.depth_hw()[::stride_px, ::stride_px]
    rows, cols = np.nonzero(depth_hw > 0)
    points_n3 = pixels_to_camera(cols * stride_px, rows * stride_px, depth_hw[rows, cols], keyframe.intrinsics)
    return points_n3 @ keyframe.world_T_cam[:3, :3].T + keyframe.world_T_cam[:3, 3]


class _Rebuild:
    """A TSDF being re-integrated from a snapshot of the keyframes in a thread of its own; the
    frames fused meanwhile are kept to be fused into it before it replaces the live one."""

    def __init__(self, config: TsdfConfig, keyframes: list[Keyframe]):
        self.fuser = TsdfFuser(config)
        self.fused_since: list[tuple[np.ndarray, Intrinsics, np.ndarray]] = []
        self.error: Exception | None = None
        self.thread = threading.Thread(target=self._run, args=(keyframes,), name='tsdf-rebuild', daemon=True)
        self.thread.start()

    def _run(self, keyframes: list[Keyframe]) -> None:
        try:
            for k in keyframes:
                self.fuser.integrate(k.depth_hw(), k.intrinsics, k.world_T_cam)
        except Exception as err:  # noqa: BLE001 -- reported by the map when it swaps
            self.error = err


@dataclass(frozen=True)
class FuseResult:
    """pixels: wall pixels fused; stored: 'added', 'replaced' or 'none' (no wall pixel);
    new_T_old: the map correction applied (and the TSDF rebuilt) before fusing, when one was verified."""

    pixels: int
    stored: str
    new_T_old: np.ndarray | None = None


class WallMap:
    """TSDF of the wall pixels plus its keyframe store and the retired walls of the keyframes the
    store gave up, with verified map-frame corrections (rebuilds) and save/load.

    background: rebuilds (after a correction, or to bound the TSDF) run in a thread of their own
    and replace the live TSDF when done, so the caller (a node's executor) is never blocked for the
    seconds a rebuild of hundreds of keyframes takes; False (offline use): at once.
    `revision` increases whenever the fused surface changes (a fused frame, a rebuild, a reset,
    a load): publish the wall points when it moved."""

    def __init__(self, tsdf_config: TsdfConfig = TsdfConfig(),
                 store_config: KeyframeStoreConfig = KeyframeStoreConfig(),
                 jump_config: PoseJumpConfig = PoseJumpConfig(), background: bool = False):
        self.fuser = TsdfFuser(tsdf_config)
        self.store = KeyframeStore(store_config)
        self.retired = RetiredWalls(tsdf_config.voxel_size_m, store_config.max_retired_points)
        self.jumps = JumpDecision(jump_config, voxel_m=tsdf_config.voxel_size_m)
        self.background = background
        self.revision = 0
        self.rebuilds = 0
        self.loaded_extra_arrays: dict[str, np.ndarray] = {}     # the extra arrays of the last load
        self._rebuild: _Rebuild | None = None
        self._evicted_since_rebuild = 0

    @property
    def pose_jumps(self) -> int:
        """Map-frame corrections applied so far."""
        return self.jumps.counts['accepted']

    @property
    def frames_integrated(self) -> int:
        return self.fuser.frames_integrated

    def integrate(self, stamp_ns: int, depth_hw: np.ndarray, intrinsics: Intrinsics, world_T_cam: np.ndarray,
                  mask_hw: np.ndarray | None = None) -> FuseResult:
        """Check for a map-frame correction (apply it and rebuild on a verified one), then fuse the
        depth (metres) of the pixels where mask_hw is true and store the frame as a keyframe."""
        if depth_hw.shape != (intrinsics.height, intrinsics.width):
            raise InputError(f'depth is {depth_hw.shape[1]}x{depth_hw.shape[0]} but camera_info says '
                             f'{intrinsics.width}x{intrinsics.height}')
        world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
        wall_depth_hw = self.fuser.masked_depth(depth_hw, mask_hw)
        new_T_old = None
        if self.jumps.config.enabled:
            decision = self.jumps.observe(View.of(stamp_ns, self.fuser.masked_depth(depth_hw), intrinsics, world_T_cam),
                                          lambda: frame_points(wall_depth_hw, intrinsics), self.wall_points)
            if decision is not None:
                new_T_old, since_ns = decision
                self.correct(new_T_old, since_ns)
        self.poll()
        depth_mm_hw = np.round(wall_depth_hw * 1000.0).astype(np.uint16)
        fused_depth_hw = depth_mm_hw.astype(np.float32) * np.float32(0.001)
        pixels = self.fuser.integrate(fused_depth_hw, intrinsics, world_T_cam)
        if pixels == 0:
            return FuseResult(0, 'none', new_T_old)
        if self._rebuild is not None:
            self._rebuild.fused_since.append((fused_depth_hw, intrinsics, world_T_cam))
        self.revision += 1
        stored = self.store.add(Keyframe(int(stamp_ns), world_T_cam, intrinsics,
                                         Keyframe.encode_depth_mm(depth_mm_hw)))
        evicted = self.store.take_evicted()
        if evicted:
            self.retired.add(np.vstack([keyframe_points(k) for k in evicted]), _centres(evicted))
            self._evicted_since_rebuild += len(evicted)
            if self._evicted_since_rebuild >= self.store.config.max_keyframes and self._rebuild is None:
                self.rebuild()          # the TSDF still holds the dropped frames: bound it by the store
        return FuseResult(pixels, stored, new_T_old)

    def correct(self, new_T_old: np.ndarray, before_stamp_ns: int | None = None) -> None:
        """Move the keyframes (all, or those stamped before before_stamp_ns) into the corrected map
        frame and rebuild the TSDF from them."""
        new_T_old = np.asarray(new_T_old, dtype=np.float64)
        self.store.correct(new_T_old, before_stamp_ns)
        self.retired.transform(new_T_old)        # retired keyframes are older than any correction
        self.rebuild()

    def rebuild(self) -> None:
        """A fresh TSDF from the stored keyframes, oldest first: at once, or with `background` in a
        thread (a rebuild already running is replaced by this one)."""
        self._evicted_since_rebuild = 0
        self._rebuild = _Rebuild(self.fuser.config, list(self.store.keyframes))
        if not self.background:
            self.wait_for_rebuild()

    @property
    def rebuilding(self) -> bool:
        return self._rebuild is not None

    def poll(self) -> bool:
        """Swap in a finished background rebuild (the frames fused meanwhile fused into it first);
        True when one was swapped in."""
        job = self._rebuild
        if job is None or job.thread.is_alive():
            return False
        self._rebuild = None
        if job.error is not None:
            raise InputError(f'the TSDF rebuild failed ({job.error}); the map keeps the TSDF it had')
        for depth_hw, intrinsics, world_T_cam in job.fused_since:
            job.fuser.integrate(depth_hw, intrinsics, world_T_cam)
        self.fuser = job.fuser
        self.rebuilds += 1
        self.revision += 1
        return True

    def wait_for_rebuild(self) -> None:
        """Block until a running rebuild is done and swapped in."""
        if self._rebuild is not None:
            self._rebuild.thread.join()
            self.poll()

    def reset(self) -> None:
        """Start over: empty TSDF, empty store, no retired walls, no previous frame."""
        self._rebuild = None          # a running rebuild finishes into nothing
        self.fuser.reset()
        self.store.clear()
        self.retired.clear()
        self.jumps.reset()
        self.revision += 1

    def wall_points(self) -> np.ndarray:
        """The fused wall surface as (N, 3) float64 points in `map`, metres: the TSDF's surface and
        the retired walls (voxel-downsampled together when there are retired walls)."""
        self.poll()
        points_n3 = self.fuser.wall_points()
        if len(self.retired.points_n3) == 0:
            return points_n3
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
            np.vstack([points_n3, self.retired.points_n3.astype(np.float64)])))
        return np.asarray(cloud.voxel_down_sample(self.fuser.config.voxel_size_m).points, np.float64)

    def viewpoints(self) -> np.ndarray:
        """The camera centres (k, 3) in `map`, metres, of the retired keyframes (one per
        0.1 m cell) and of the stored ones (where the camera was)."""
        return np.vstack([self.retired.viewpoints_n3.astype(np.float64), _centres(self.store.keyframes)])

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path, extra_arrays: dict[str, np.ndarray] | None = None) -> Path:
        """Write the keyframes (and extra_arrays, saved as `extra_<name>`, read back by `load` into
        `loaded_extra_arrays`) to `path` atomically (.npz, no pickle)."""
        kfs = self.store.keyframes
        blobs = [k.depth_png for k in kfs]
        buf = io.BytesIO()
        np.savez(buf, format=np.array(STATE_FORMAT),
                 stamps_ns=np.array([k.stamp_ns for k in kfs], np.int64),
                 poses_k44=np.array([k.world_T_cam for k in kfs], np.float64).reshape(-1, 4, 4),
                 intrinsics_k6=np.array([[k.intrinsics.fx, k.intrinsics.fy, k.intrinsics.cx, k.intrinsics.cy,
                                          k.intrinsics.width, k.intrinsics.height] for k in kfs],
                                        np.float64).reshape(-1, 6),
                 depth_png=np.frombuffer(b''.join(blobs), np.uint8),
                 depth_png_offsets=np.cumsum([0] + [len(b) for b in blobs]).astype(np.int64),
                 retired_points_n3=self.retired.points_n3, retired_voxel_m=np.array(self.retired.voxel_m),
                 retired_viewpoints_n3=self.retired.viewpoints_n3,
                 **{f'extra_{k}': v for k, v in (extra_arrays or {}).items()})
        return atomic_write_bytes(path, buf.getvalue())

    def load(self, path: str | Path) -> int:
        """Replace the map by the one saved at `path` (TSDF rebuilt from its keyframes, at once or in
        the background; beyond max_keyframes the oldest become retired walls); returns the
        keyframes read. StateError (the map unchanged) when the file is missing or corrupt."""
        path = Path(path).expanduser()
        keyframes, retired_n3, retired_voxel_m, retired_viewpoints_n3, extra = _read_keyframes(
            path, read_state_bytes(path))
        self.reset()
        self.loaded_extra_arrays = extra
        cap = int(self.store.config.max_keyframes)
        self.store.set(keyframes[-cap:])
        self.retired.points_n3, self.retired.voxel_m = retired_n3, max(retired_voxel_m, self.retired.base_voxel_m)
        self.retired.viewpoints_n3 = retired_viewpoints_n3
        if len(keyframes) > cap:      # saved with a larger max_keyframes: the oldest are retired, not lost
            self.retired.add(np.vstack([keyframe_points(k) for k in keyframes[:-cap]]), _centres(keyframes[:-cap]))
        self.rebuild()
        return len(keyframes)


def _read_keyframes(path: Path, data: bytes
                    ) -> tuple[list[Keyframe], np.ndarray, float, np.ndarray, dict[str, np.ndarray]]:
    """(keyframes, retired wall points (n, 3) float32, their voxel, the retired keyframes' camera
    centres (k, 3) float32, the extra arrays by name) of a saved map (a map saved before retired
    walls or their viewpoints were kept has none)."""
    corrupt = f'the state file {path} is corrupt'
    fix = 'delete it (the node then starts empty) or save again'
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise StateError(f'{corrupt} (not a readable .npz: {err}); {fix}') from err
    if str(arrays.get('format', '')) != STATE_FORMAT:
        raise StateError(f'{corrupt} or not a wall map (format {arrays.get("format")!r}, expected '
                         f'{STATE_FORMAT!r}); {fix}')
    try:
        stamps, poses, intr = arrays['stamps_ns'], arrays['poses_k44'], arrays['intrinsics_k6']
        blob, offsets = arrays['depth_png'].tobytes(), arrays['depth_png_offsets']
        k = len(stamps)
        if poses.shape != (k, 4, 4) or intr.shape != (k, 6) or offsets.shape != (k + 1,) or offsets[-1] != len(blob):
            raise InputError(f'inconsistent array shapes {poses.shape}, {intr.shape}, {offsets.shape}')
        if not (np.isfinite(poses).all() and np.isfinite(intr).all()):
            raise InputError('non-finite poses or intrinsics')
        keyframes = []
        for i in range(k):
            fx, fy, cx, cy, w, h = intr[i]
            kf = Keyframe(int(stamps[i]), poses[i].copy(), Intrinsics(fx, fy, cx, cy, int(w), int(h)),
                          blob[offsets[i]:offsets[i + 1]])
            kf.depth_hw()  # decodes, or raises InputError
            keyframes.append(kf)
        retired_n3 = arrays.get('retired_points_n3', np.zeros((0, 3), np.float32)).astype(np.float32)
        retired_voxel_m = float(arrays.get('retired_voxel_m', 0.0))
        retired_viewpoints_n3 = arrays.get('retired_viewpoints_n3', np.zeros((0, 3), np.float32)).astype(np.float32)
        for name, array in (('wall points', retired_n3), ('viewpoints', retired_viewpoints_n3)):
            if array.ndim != 2 or array.shape[1] != 3 or not np.isfinite(array).all():
                raise InputError(f'retired {name} of shape {array.shape} (or not finite)')
    except (KeyError, ValueError, IndexError, TypeError) as err:  # InputError is a ValueError
        raise StateError(f'{corrupt} ({err}); {fix}') from err
    extra = {k[len('extra_'):]: v for k, v in arrays.items() if k.startswith('extra_')}
    return keyframes, retired_n3, retired_voxel_m, retired_viewpoints_n3, extra
