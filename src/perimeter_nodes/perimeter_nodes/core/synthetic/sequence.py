"""A synthetic posed camera sequence of one random room (or a whole floor: kind 'apartment' or
'house'), rendered lazily frame by frame.

Everything is drawn from independent random streams of one seed, so a seed gives byte-identical
frames no matter which frames are rendered or in which order.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..types import Intrinsics
from .apartment import Apartment, sample_apartment
from .apartment_scene import apartment_tour, build_apartment_scene
from .house import sample_house
from .render import RenderedView, SensorModel, render
from .rooms import FLOORPLAN_KINDS, FloorPlan, sample_floorplan
from .scene import SynthScene, build_scene
from .trajectory import PATH_KINDS, camera_path

FIRST_STAMP_NS = 1_700_000_000 * 10**9      # stamp of frame 0
HFOV_RANGE_DEG = (60.0, 70.0)
OCCLUDER_HEIGHT_M = 1.2                     # furniture taller than this hides the wall behind it
_PLAN, _SCENE, _PATH, _CAMERA, _NOISE, _DROPS = range(6)     # random stream ids
FLOOR_KINDS = {'apartment': sample_apartment, 'house': sample_house}     # floors of many rooms, toured
SCENE_KINDS = (*FLOORPLAN_KINDS, *FLOOR_KINDS)


@dataclass(frozen=True)
class SynthConfig:
    """What to generate. kind: floor plan kind, or a floor of many rooms ('apartment': 4-8 rooms,
    'house': 10-17), walked through by a tour of every room squeezed or stretched to n_frames, or as
    long as it takes at rate_hz with n_frames None (path_kind must be None); None: random room;
    path_kind: one of PATH_KINDS (None: random, mostly walk); hfov_deg: horizontal field of view (None: random in 60-70 degrees);
    rate_hz: frame rate; noise: add sensor noise to the images; dropped_frames: the fraction of the
    n_frames lost by the stream, in bursts of 1-4 frames (the stamps skip them); relocalisation:
    (dx_m, dy_m, yaw_deg) of a map frame that the poses of the first half of the stream are given in
    (a localiser that corrects its map frame half-way; the images and the ground truth are in the
    true frame), or None; halls: a single room's doors mostly open onto a hall (`scene.build_scene`),
    else all onto the outdoors."""

    seed: int = 0
    kind: str | None = None
    n_frames: int | None = 200
    width: int = 320
    height: int = 240
    rate_hz: float = 15.0
    clutter: bool = True
    path_kind: str | None = None
    hfov_deg: float | None = None
    noise: bool = True
    dropped_frames: float = 0.0
    relocalisation: tuple[float, float, float] | None = None
    halls: bool = True

    def __post_init__(self) -> None:
        if self.kind is not None and self.kind not in SCENE_KINDS:
            raise ConfigError(f'unknown floor plan kind {self.kind!r}: use one of {SCENE_KINDS} or None')
        if self.kind in FLOOR_KINDS and self.path_kind is not None:
            raise ConfigError(f"a {self.kind} is walked by its own tour of the rooms: give no path_kind "
                              f"(got {self.path_kind!r})")
        if self.path_kind is not None and self.path_kind not in PATH_KINDS:
            raise ConfigError(f'unknown path kind {self.path_kind!r}: use one of {PATH_KINDS} or None')
        if self.n_frames is None and self.kind not in FLOOR_KINDS:
            raise ConfigError(f'n_frames None (as long as the tour takes) is for kinds {tuple(FLOOR_KINDS)} only: '
                              'give n_frames')
        too_few = self.n_frames is not None and self.n_frames < 1
        if too_few or self.width < 8 or self.height < 8 or not self.rate_hz > 0:
            raise ConfigError(f'need n_frames >= 1, an image of at least 8 x 8 and rate_hz > 0, got {self}')
        if self.hfov_deg is not None and not 10.0 <= self.hfov_deg <= 150.0:
            raise ConfigError(f'hfov_deg={self.hfov_deg} is outside 10-150 degrees')
        if not 0.0 <= self.dropped_frames <= 0.5:
            raise ConfigError(f'dropped_frames={self.dropped_frames} is outside 0-0.5')
        if self.relocalisation is not None and len(self.relocalisation) != 3:
            raise ConfigError(f'relocalisation must be (dx_m, dy_m, yaw_deg), got {self.relocalisation}')


def _stream(seed: int, stream: int, *index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream, *index)))


@dataclass(frozen=True, eq=False)
class SynthSequence:
    """n frames of a room: poses_n44 are the true `world_T_cam` (optical frame -> `map`) the frames
    are rendered from, published_poses_n44 the poses the stream reports (the same unless
    `config.relocalisation`), stamps_ns their header stamps, exposure_n the per-frame exposure
    drift; frames are rendered on demand."""

    config: SynthConfig
    plan: FloorPlan
    scene: SynthScene
    intrinsics: Intrinsics
    sensor: SensorModel
    poses_n44: np.ndarray
    stamps_ns: np.ndarray
    exposure_n: np.ndarray
    published_poses_n44: np.ndarray
    apartment: Apartment | None = None

    def __len__(self) -> int:
        return len(self.poses_n44)

    def render_frame(self, index: int) -> RenderedView:
        """The frame `index` (0-based); the same bytes every time."""
        return render(self.scene, self.intrinsics, self.poses_n44[index], _stream(self.config.seed, _NOISE, index),
                      noise=self.config.noise, exposure=float(self.exposure_n[index]), sensor=self.sensor)

    def frames(self) -> Iterator[tuple[int, RenderedView]]:
        """(stamp_ns, view) of every frame in order, rendered one at a time."""
        for index in range(len(self)):
            yield int(self.stamps_ns[index]), self.render_frame(index)

    def ground_truth(self) -> dict:
        """The `.gt.json` content: the exterior wall polygon (ccw, metres) and room height in `map`;
        an apartment's also its rooms and openings (the layout of perimeter.json, plus room names)."""
        doc = {'frame_id': 'map', 'polygon': self.plan.polygon_n2.tolist(), 'height': self.plan.height_m}
        if self.apartment is not None:
            doc['rooms'] = [{'id': r.id, 'name': r.name, 'polygon': r.polygon_n2.tolist(),
                             'area_m2': round(r.area_m2, 3)} for r in self.apartment.rooms]
            doc['openings'] = [{'kind': o.kind, 'p0': o.p0_2.tolist(), 'p1': o.p1_2.tolist(), 'bottom_m': o.bottom_m,
                                'top_m': o.top_m, 'rooms': list(o.rooms)} for o in self.apartment.openings]
        return doc


def generate(config: SynthConfig) -> SynthSequence:
    """Draw the room, scene, camera and path of `config` (no frame is rendered yet)."""
    seed = config.seed
    apartment = None
    if config.kind in FLOOR_KINDS:
        apartment = FLOOR_KINDS[config.kind](_stream(seed, _PLAN))
        plan = FloorPlan(apartment.outline_n2, apartment.height_m, config.kind)
        scene = build_apartment_scene(apartment, _stream(seed, _SCENE), clutter=config.clutter)
    else:
        plan = sample_floorplan(_stream(seed, _PLAN), config.kind)
        scene = build_scene(plan, _stream(seed, _SCENE), clutter=config.clutter, halls=config.halls)
    camera_rng = _stream(seed, _CAMERA)
    hfov_deg = config.hfov_deg if config.hfov_deg is not None else camera_rng.uniform(*HFOV_RANGE_DEG)
    focal_px = 0.5 * config.width / np.tan(np.radians(hfov_deg) / 2.0)
    principal_offset_2 = camera_rng.uniform(-0.01, 0.01, size=2) * [config.width, config.height]
    intrinsics = Intrinsics(focal_px, focal_px, (config.width - 1) / 2.0 + principal_offset_2[0],
                            (config.height - 1) / 2.0 + principal_offset_2[1], config.width, config.height)
    sensor = SensorModel(read_noise=camera_rng.uniform(0.004, 0.015), shot_noise=camera_rng.uniform(0.01, 0.03),
                         vignetting=camera_rng.uniform(0.1, 0.4), target_brightness=camera_rng.uniform(0.16, 0.28),
                         auto_exposure=camera_rng.uniform(0.6, 0.9))
    path_kind = config.path_kind or ('walk' if camera_rng.random() < 0.7 else 'robot')
    occluders_m2 = [footprint_m2 for footprint_m2, height_m in zip(scene.furniture_footprints_m2,
                                                                  scene.furniture_heights_m)
                    if height_m > OCCLUDER_HEIGHT_M]
    if apartment is not None:
        poses_n44 = apartment_tour(apartment, _stream(seed, _PATH), config.n_frames, config.rate_hz)
    else:
        poses_n44 = camera_path(plan, _stream(seed, _PATH), config.n_frames, config.rate_hz, path_kind,
                                scene.furniture_footprints_m2, hfov_deg, occluders_m2)
    n_frames = len(poses_n44)
    t_s = np.arange(n_frames) / config.rate_hz
    stamps_ns = FIRST_STAMP_NS + np.round(t_s * 1e9).astype(np.int64)
    exposure_n = 1.0 + 0.08 * np.sin(2 * np.pi * camera_rng.uniform(0.03, 0.1) * t_s + camera_rng.uniform(0, 6.3))
    keep_n = _kept_frames(_stream(seed, _DROPS), n_frames, config.dropped_frames)
    poses_n44, stamps_ns, exposure_n = poses_n44[keep_n], stamps_ns[keep_n], exposure_n[keep_n]
    published_n44 = poses_n44.copy()
    if config.relocalisation is not None:
        dx_m, dy_m, yaw_deg = config.relocalisation
        c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        old_T_true = np.array([[c, -s, 0, dx_m], [s, c, 0, dy_m], [0, 0, 1, 0], [0, 0, 0, 1]], np.float64)
        half = len(poses_n44) // 2
        published_n44[:half] = old_T_true @ poses_n44[:half]
    return SynthSequence(config, plan, scene, intrinsics, sensor, poses_n44, stamps_ns, exposure_n, published_n44,
                         apartment)


def _kept_frames(rng: np.random.Generator, n_frames: int, fraction: float) -> np.ndarray:
    """(n,) bool: the frames a stream that loses `fraction` of them in bursts of 1-4 keeps (the
    first and last always kept)."""
    keep_n = np.ones(n_frames, bool)
    while n_frames > 2 and (~keep_n).mean() < fraction:
        start = int(rng.integers(1, n_frames - 1))
        keep_n[start:min(start + int(rng.integers(1, 5)), n_frames - 1)] = False
    return keep_n


def generate_sequence(seed: int, kind: str | None, n_frames: int, width: int, height: int, rate_hz: float,
                      clutter: bool = True) -> SynthSequence:
    """`generate` with the other SynthConfig options at their defaults."""
    return generate(SynthConfig(seed=seed, kind=kind, n_frames=n_frames, width=width, height=height,
                                rate_hz=rate_hz, clutter=clutter))
