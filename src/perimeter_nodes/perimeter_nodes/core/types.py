"""Plain data types shared by the stages. Frames: world `map` is z up, metres; camera optical
frame is x right, y down, z forward; poses are `world_T_cam` (4x4, camera -> world)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

# Semantic label codes of /perimeter/labels and /groundtruth/labels (mono8).
LABEL_OTHER, LABEL_FLOOR, LABEL_WALL, LABEL_CEILING = 0, 1, 2, 3
# /perimeter/labels of a network with a layout head also carries the empty room's floor in the
# high bits: LAYOUT_FLAG on every pixel of such a frame, LAYOUT_FLOOR_FLAG where the pixel would
# show the floor if the room were empty; the class is the value & LABEL_CLASS_MASK.
LABEL_CLASS_MASK, LAYOUT_FLAG, LAYOUT_FLOOR_FLAG = 0x0F, 0x40, 0x80


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of `width` x `height`."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        vals = (self.fx, self.fy, self.cx, self.cy)
        if not all(np.isfinite(v) for v in vals) or self.fx <= 0 or self.fy <= 0:
            raise InputError(f'invalid intrinsics fx={self.fx} fy={self.fy} cx={self.cx} cy={self.cy}: '
                             'focal lengths must be finite and positive (is camera_info K all zero?)')
        if self.width <= 0 or self.height <= 0:
            raise InputError(f'invalid image size {self.width}x{self.height} in intrinsics')

    @property
    def K_33(self) -> np.ndarray:
        """3x3 camera matrix (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K_33: np.ndarray, width: int, height: int) -> 'Intrinsics':
        K = np.asarray(K_33, dtype=np.float64).reshape(3, 3)
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))

    def scaled(self, width: int, height: int) -> 'Intrinsics':
        """Intrinsics of the same camera resampled to `width` x `height`."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5,
                          int(width), int(height))


@dataclass(frozen=True)
class PosedFrame:
    """One time-matched observation.

    rgb_hw3: uint8 RGB image; depth_hw: float32 metres, 0 where unknown (or None for RGB-only);
    world_T_cam: 4x4 float64 pose of the optical frame in `map`; stamp_ns: header stamp.
    """

    stamp_ns: int
    rgb_hw3: np.ndarray
    intrinsics: Intrinsics
    world_T_cam: np.ndarray
    depth_hw: np.ndarray | None = None
    labels_hw: np.ndarray | None = None


@dataclass(frozen=True)
class WallSupport:
    """Evidence behind one polygon edge: edge i runs from vertex i to vertex i+1. measured: it lies
    on a fitted wall (False: inferred to close the polygon); open: no wall was seen there at all
    (the edge only closes the outline of a room seen in part)."""

    n_points: int
    observed_length_m: float
    measured: bool
    open: bool = False


@dataclass(frozen=True)
class PerimeterEstimate:
    """A closed room perimeter in `map`.

    polygon_n2: counter-clockwise vertices in metres, first vertex not repeated.
    walls: one WallSupport per edge (edge i = vertex i -> vertex i+1 mod n).
    timings_ms: per-step wall-clock times of the estimate.
    """

    polygon_n2: np.ndarray
    walls: tuple[WallSupport, ...] = ()
    timings_ms: dict = field(default_factory=dict)

    @property
    def closed(self) -> bool:
        """False when the walls seen do not close the room: some edges are open (WallSupport.open)."""
        return not any(w.open for w in self.walls)

    @property
    def area_m2(self) -> float:
        x, y = self.polygon_n2[:, 0], self.polygon_n2[:, 1]
        return float(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    @property
    def perimeter_m(self) -> float:
        d = np.diff(np.vstack([self.polygon_n2, self.polygon_n2[:1]]), axis=0)
        return float(np.linalg.norm(d, axis=1).sum())
