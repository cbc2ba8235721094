"""The fusion stage: labelled, posed frames in, the room's wall points (and the viewpoints they
were seen from) out, in `map`.

- Depth frames (sensor depth, or stereo depth of keyframes) fuse their wall pixels into the TSDF
  of a `WallMap` (its keyframe store, map-frame corrections, save and load). While the camera has
  no depth of its own, wall pixels are first filled from the floor and ceiling contacts
  (`wall_completion`, core/fusion/completion.py).
- Every labelled frame of a camera without depth (`floor_scan: auto`, or always with `on`) is a
  virtual laser scan on the floor plane (core/fusion/floor_scan.py), fused in a 2D wall-evidence
  grid. It needs the floor height: `floor_z_m` when given (finite), else the one measured from
  stereo depth of floor pixels; frames scanned before it is known are kept and fused then.
- The wall points are the TSDF's surface (less the walls seen only through a doorway: a hall's,
  through an open door) and, once the floor scan has walls, its wall cells that a
  viewpoint sees unhidden by nearer ones; for a camera without depth the floor scan's alone
  (`floor_scan_with_stereo_walls`: both), since a plain camera's stereo walls are a diffuse cloud.

The tsdf_fuser node and `core.pipeline.Pipeline` run this one class.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..config import setting
from ..errors import ConfigError, InputError
from ..types import LABEL_WALL, Intrinsics
from .completion import CompletionConfig, WallCompleter
from .floor_scan import FloorScanConfig, FloorScanMap, scan_from_labels, seen_only_through_doorways
from .map_store import FuseResult, KeyframeStoreConfig, WallMap
from .relocalisation import PoseJumpConfig
from .tsdf import TsdfConfig

MODES = ('auto', 'on', 'off')
_FLOOR_SCAN_PREFIX = 'floor_scan_'


@dataclass(frozen=True)
class FusionConfig:
    """floor_scan / wall_completion: 'auto' (while the camera has no depth of its own), 'on', 'off';
    floor_z_m: the floor's height in `map` (m; NaN: measure it from stereo floor depth);
    floor_scan_with_stereo_walls: for a camera without depth, the TSDF's (stereo) walls as well."""

    tsdf: TsdfConfig = field(default_factory=TsdfConfig)
    store: KeyframeStoreConfig = field(default_factory=KeyframeStoreConfig)
    jumps: PoseJumpConfig = field(default_factory=PoseJumpConfig)
    scan: FloorScanConfig = field(default_factory=FloorScanConfig)
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    floor_scan: str = setting('auto',
                              'fuse each labelled frame as a virtual laser scan of the wall contacts on the floor '
                              'plane: auto (while the camera publishes no depth), on, off',
                              choices=MODES)
    wall_completion: str = setting('auto',
                                   'fill wall pixels from the floor and ceiling contacts: auto (while the camera '
                                   'publishes no depth), on, off',
                                   choices=MODES)
    floor_z_m: float = setting(float('nan'),
                               "height of the floor in the world frame (m): 0 for a robot's map on the floor, what "
                               "a headset's SLAM reports; NaN: measure it from stereo depth of the floor. A change "
                               "takes effect at the next frame (the stored floor scans are re-fused)",
                               runtime=True)
    floor_scan_with_stereo_walls: bool = setting(False,
                                                 "RGB-only: publish the TSDF (stereo) wall points with the floor "
                                                 "scan's walls once it has some (default: the floor scan's alone)")

    def __post_init__(self) -> None:
        for name in ('floor_scan', 'wall_completion'):
            if getattr(self, name) not in MODES:
                raise ConfigError(f'{name} must be one of {", ".join(MODES)}, got {getattr(self, name)!r}')


class WallFusion:
    """The fused walls of one stream. camera_depth: whether the camera has depth of its own (it
    decides the 'auto' modes; the node updates it as the depth topic comes and goes).
    background: TSDF rebuilds in a thread of their own (a node), or at once (offline)."""

    def __init__(self, config: FusionConfig = FusionConfig(), camera_depth: bool = True,
                 background: bool = False) -> None:
        self.config = config
        self.camera_depth = camera_depth
        self.floor_z_m = float(config.floor_z_m)        # given floor height; runtime changes set it
        self.map = WallMap(config.tsdf, config.store, config.jumps, background=background)
        self.completer = WallCompleter(config.completion)
        self.scan_map = FloorScanMap(config.scan)
        self.latest_stamp_ns = 0

    # ------------------------------------------------------------ modes
    @property
    def scans(self) -> bool:
        """Whether labelled frames are fused as floor scans."""
        mode = self.config.floor_scan
        return mode == 'on' or (mode == 'auto' and not self.camera_depth)

    @property
    def completes(self) -> bool:
        mode = self.config.wall_completion
        return mode == 'on' or (mode == 'auto' and not self.camera_depth)

    @property
    def needs_stereo(self) -> bool:
        """Whether stereo depth is of use: always for a camera with depth of its own (its depth is
        fused whatever made it, and mvs_depth's stereo stands in when the sensor's stops); for one
        without, while the TSDF of its walls is what the map publishes (no floor scans, or
        `floor_scan_with_stereo_walls`), the floor height is measured from it (`floor_z_m` not
        given), or the floor scan has no wall yet (the TSDF's walls stand in for it, `wall_cloud`).
        Otherwise a keyframe's depth would cost its stereo (a few hundred ms on a CPU) and change
        nothing."""
        if self.camera_depth or not self.scans or self.config.floor_scan_with_stereo_walls \
                or not np.isfinite(self.floor_z_m):
            return True
        return not self.scan_map.has_walls()

    def floor_z(self) -> tuple[float | None, str]:
        """The floor height to scan on and where it comes from."""
        if np.isfinite(self.floor_z_m):
            return self.floor_z_m, 'parameter floor_z_m'
        measured = self.completer.floor_estimate()
        if measured is None:
            return None, 'unknown: no stereo floor depth yet (set floor_z_m if it is known)'
        z, n, spread = measured
        return z, f'measured from stereo floor depth of {n} frames (spread {spread:.3f} m)'

    # ------------------------------------------------------------ fusion
    def fuse_depth(self, stamp_ns: int, depth_hw: np.ndarray, labels_hw: np.ndarray, intrinsics: Intrinsics,
                   world_T_cam: np.ndarray) -> FuseResult:
        """Fuse the wall pixels of a depth frame (labels of another size are resized to the depth's);
        a verified map-frame correction moves the floor scans too. Raises InputError on a frame that
        does not fit its intrinsics."""
        if labels_hw.shape != depth_hw.shape:       # e.g. the network's labels of the colour image
            labels_hw = cv2.resize(labels_hw, depth_hw.shape[::-1], interpolation=cv2.INTER_NEAREST)
        if self.completes:
            depth_hw = self.completer.complete(depth_hw, labels_hw, intrinsics.K_33, world_T_cam)
        result = self.map.integrate(stamp_ns, depth_hw, intrinsics, world_T_cam, labels_hw == LABEL_WALL)
        if result.new_T_old is not None:
            self.scan_map.correct(result.new_T_old, before_stamp_ns=stamp_ns)
        self.latest_stamp_ns = max(self.latest_stamp_ns, int(stamp_ns))
        return result

    def fuse_scan(self, stamp_ns: int, labels_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray,
                  layout_floor_hw: np.ndarray | None = None) -> bool:
        """Fuse one labelled frame as a floor scan (K_33 of the labels' grid; the empty room's floor
        where the network gives it: `scan_from_labels`); returns whether the floor height is known
        (False: the scan is kept and fused once it is)."""
        floor_z, _ = self.floor_z()
        # a given floor is taken as it is, a measured one once it moved by more than the tolerance
        tolerance_m = 0.0 if np.isfinite(self.floor_z_m) else self.scan_map.config.level_tolerance_m
        if floor_z is not None and (self.scan_map.floor_z_m is None
                                    or abs(floor_z - self.scan_map.floor_z_m) > tolerance_m):
            self.scan_map.set_floor_z(floor_z)
        self.scan_map.add(scan_from_labels(labels_hw, K_33, world_T_cam, self.scan_map.config, layout_floor_hw),
                          stamp_ns)
        self.latest_stamp_ns = max(self.latest_stamp_ns, int(stamp_ns))
        return self.scan_map.floor_z_m is not None

    # ------------------------------------------------------------ output
    @property
    def revision(self) -> tuple[int, int]:
        """Changes whenever the wall points may have changed."""
        return self.map.revision, self.scan_map.revision

    def viewpoints(self) -> np.ndarray:
        """(n, 3) camera centres in `map`: the stored keyframes' and the floor scans'."""
        return np.vstack([self.map.viewpoints(), self.scan_map.viewpoints()])

    def wall_points(self, viewpoints_n3: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) wall points in `map` (see the module). viewpoints_n3: `viewpoints()`, when the caller has it."""
        return self.wall_cloud(viewpoints_n3)[0]

    def wall_cloud(self, viewpoints_n3: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """(`wall_points`, visible): visible when they are the floor scan's wall cells alone, each
        seen from a viewpoint unhidden by nearer walls (no wall behind another: the perimeter
        stage needs no culling of them)."""
        viewpoints_n3 = self.viewpoints() if viewpoints_n3 is None else viewpoints_n3
        if self.scan_map.floor_z_m is None or not self.scan_map.scans:
            return self._tsdf_walls(viewpoints_n3), False
        floor_n3 = self.scan_map.visible_wall_points(viewpoints_n3[:, :2])
        if len(floor_n3) and not self.camera_depth and not self.config.floor_scan_with_stereo_walls:
            return floor_n3, True     # the TSDF's surface is not extracted at all
        return np.vstack([self._tsdf_walls(viewpoints_n3), floor_n3]), False

    def _tsdf_walls(self, viewpoints_n3: np.ndarray) -> np.ndarray:
        """The TSDF's wall points less those seen only through a doorway (the walls of a hall seen
        through an open door: `seen_only_through_doorways`, the floor scan's doorway test)."""
        points_n3 = self.map.wall_points()
        return points_n3[~seen_only_through_doorways(points_n3[:, :2], viewpoints_n3[:, :2], self.scan_map.config)]

    def diagnostics(self) -> tuple[dict[str, str], dict[str, int]]:
        """(values, counters) for /diagnostics."""
        store = self.map.store
        floor_z, source = self.floor_z()
        ceiling_z = self.scan_map.ceiling_z_m if self.scan_map.ceiling_z_m is not None else self.completer.ceiling_z_m
        values = {'floor_z_m': 'unknown' if floor_z is None else f'{floor_z:.2f}', 'floor_z_source': source,
                  'ceiling_z_m': 'unknown' if ceiling_z is None else f'{ceiling_z:.2f}',
                  'floor_scan': 'on' if self.scans else 'off', 'wall_completion': 'on' if self.completes else 'off',
                  'floor_scan_frames': str(len(self.scan_map.scans)), 'floor_scan_cells': str(self.scan_map.n_cells),
                  'retired_wall_points': str(len(self.map.retired.points_n3)), 'keyframes': str(len(store)),
                  'keyframe_store_mb': f'{store.nbytes / 1e6:.1f}'}
        counters = {'floor_scan_readings_dropped': self.scan_map.dropped_readings,
                    'keyframes_replaced': store.replaced, 'keyframes_evicted': store.evicted,
                    'rebuilds': self.map.rebuilds}
        counters.update({f'jumps_{name}': count for name, count in self.map.jumps.counts.items()})
        return values, counters

    # ------------------------------------------------------------ state
    def save(self, path: Path) -> Path:
        return self.map.save(path, extra_arrays={_FLOOR_SCAN_PREFIX + k: v for k, v in self.scan_map.to_arrays().items()})

    def load(self, path: Path) -> tuple[int, str]:
        """Load a saved map (the TSDF is rebuilt, in the background when so made); returns the
        keyframes loaded and a note ('' or why the floor scans start empty)."""
        n = self.map.load(path)
        scans = {k[len(_FLOOR_SCAN_PREFIX):]: v for k, v in self.map.loaded_extra_arrays.items()
                 if k.startswith(_FLOOR_SCAN_PREFIX)}
        note = ''
        try:
            if scans:
                self.scan_map.load_arrays(scans)
            else:
                self.scan_map.reset()
        except InputError as err:
            self.scan_map.reset()
            note = f'its floor scans were unreadable ({err}), so they start empty'
        if self.map.store.keyframes:
            self.latest_stamp_ns = max(k.stamp_ns for k in self.map.store.keyframes)
        return n, note

    def reset(self) -> None:
        self.map.reset()
        self.completer.reset()
        self.scan_map.reset()
