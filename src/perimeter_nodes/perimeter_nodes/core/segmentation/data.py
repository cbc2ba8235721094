"""Training data of the wall segmentation network.

- Synthetic frames: random rooms of `core.synthetic` seen from random camera poses, with their exact
  labels, rendered once into an on-disk cache (`rgb_nhw3.npy`, `labels_nhw.npy`, `meta.json`).
- Real pseudo-labels: RGB-D captures labelled by the `GeometricSegmenter` on the sensor depth and
  the pose's gravity; pixels where the geometry is not decisive (no depth, depth edges, normals
  neither vertical nor horizontal) are IGNORE_LABEL.
  Each capture is split in frame order: even-indexed frames of the first half train, odd-indexed
  frames of the first half validate, the second half is held out for measurement. Their layout
  target is the empty floor of the RGB-D perimeter of the first half.
- Augmentations of the paper: random scaling and cropping, horizontal flips, then a random
  sequence of contrast, Gaussian noise and Gaussian blur (plus a per-channel colour gain).
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import shapely

from ..errors import InputError
from ..io.captures import READER_VERSION, iter_capture
from ..synthetic.freespace import free_space_parts
from ..synthetic.render import SensorModel, empty_floor_layout, empty_floor_mask, render
from ..synthetic.rooms import sample_floorplan
from ..synthetic.scene import build_scene
from ..types import Intrinsics, PosedFrame
from .evaluation import IGNORE_LABEL, GeometricReferenceConfig, geometric_reference, reference_floor_z
from .labeller import LabellerConfig

REAL_SPLITS = ('train', 'val', 'test')
SYNTHETIC_CACHE_ARRAYS = ('rgb_nhw3', 'labels_nhw', 'layout_nhw')
PSEUDO_CACHE_VERSION = 2            # of the arrays cached_pseudo_labels keeps (2: the layout)
_Z_UP_3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class CameraSampling:
    """Random camera poses inside a room: eye height (m), pitch (deg, + looks up), roll (deg),
    horizontal field of view (deg) and the share of rooms with furniture and wall art."""

    height_range_m: tuple[float, float] = (0.9, 2.0)
    pitch_range_deg: tuple[float, float] = (-40.0, 30.0)
    roll_range_deg: tuple[float, float] = (-6.0, 6.0)
    hfov_range_deg: tuple[float, float] = (50.0, 80.0)
    clutter_fraction: float = 0.85


@dataclass(frozen=True, eq=False)
class LabelledFrame:
    """One training or test frame: rgb_hw3 uint8, labels_hw uint8 (0-3, IGNORE_LABEL = no label),
    depth_hw float32 metres (0 = none) or None, K_33 and world_T_cam (4x4) of the image;
    layout_hw uint8, 1 where the empty room's floor would show (`empty_floor_mask`), 0 elsewhere,
    IGNORE_LABEL where that is not known, or None where none of it is."""

    rgb_hw3: np.ndarray
    labels_hw: np.ndarray
    depth_hw: np.ndarray | None
    K_33: np.ndarray
    world_T_cam: np.ndarray
    layout_hw: np.ndarray | None = None


def look_pose(eye_3: np.ndarray, yaw_rad: float, pitch_rad: float, roll_rad: float) -> np.ndarray:
    """4x4 world_T_cam of an optical frame (x right, y down, z forward) at `eye_3` in the z-up world,
    looking along yaw (about z, 0 = +x) and pitch (+ up), rolled about its optical axis."""
    forward_3 = np.array([np.cos(yaw_rad) * np.cos(pitch_rad), np.sin(yaw_rad) * np.cos(pitch_rad), np.sin(pitch_rad)])
    right_3 = np.cross(forward_3, _Z_UP_3)
    right_3 /= np.linalg.norm(right_3)
    down_3 = np.cross(forward_3, right_3)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    world_T_cam = np.eye(4)
    world_T_cam[:3, :3] = np.stack([c * right_3 + s * down_3, -s * right_3 + c * down_3, forward_3], axis=1)
    world_T_cam[:3, 3] = eye_3
    return world_T_cam


def synthetic_frames(seed: int, n_rooms: int, frames_per_room: int, width: int, height: int,
                     sampling: CameraSampling = CameraSampling()) -> Iterator[LabelledFrame]:
    """Render `frames_per_room` random views of each of `n_rooms` random rooms (deterministic in `seed`).

    Yields LabelledFrame with the exact labels, the rendered depth, the room's floor layout and the
    view's K and pose.
    """
    if n_rooms < 1 or frames_per_room < 1 or width < 16 or height < 16:
        raise InputError('need n_rooms >= 1, frames_per_room >= 1 and an image of at least 16x16 pixels')
    for room in range(n_rooms):
        rng = np.random.default_rng([seed, room])
        plan = sample_floorplan(rng)
        scene = build_scene(plan, rng, clutter=bool(rng.random() < sampling.clutter_fraction))
        parts = free_space_parts(plan, scene.furniture_footprints_m2) or free_space_parts(plan)
        sensor = SensorModel(read_noise=rng.uniform(0.003, 0.015), shot_noise=rng.uniform(0.01, 0.03),
                             vignetting=rng.uniform(0.05, 0.35), target_brightness=rng.uniform(0.15, 0.3))
        for _ in range(frames_per_room):
            hfov_rad = np.radians(rng.uniform(*sampling.hfov_range_deg))
            focal_px = 0.5 * width / np.tan(0.5 * hfov_rad)
            intrinsics = Intrinsics(focal_px, focal_px, (width - 1) / 2, (height - 1) / 2, width, height)
            eye_3 = np.array([*_point_in(parts, rng), rng.uniform(*sampling.height_range_m)])
            eye_3[2] = min(eye_3[2], plan.height_m - 0.3)
            pitch_rad = np.radians(rng.uniform(*sampling.pitch_range_deg))
            world_T_cam = look_pose(eye_3, rng.uniform(0, 2 * np.pi), pitch_rad,
                                    np.radians(rng.uniform(*sampling.roll_range_deg)))
            view = render(scene, intrinsics, world_T_cam, rng, exposure=float(rng.uniform(0.7, 1.3)), sensor=sensor)
            layout_hw = empty_floor_mask(plan.polygon_n2, intrinsics, world_T_cam).astype(np.uint8)
            yield LabelledFrame(view.rgb_hw3, view.labels_hw, view.depth_hw, intrinsics.K_33, world_T_cam, layout_hw)


def _point_in(parts: list, rng: np.random.Generator) -> np.ndarray:
    """A uniform random (2,) point of the union of shapely polygons `parts` (rejection sampling)."""
    areas_n = np.array([p.area for p in parts])
    part = parts[int(rng.choice(len(parts), p=areas_n / areas_n.sum()))]
    lo_x, lo_y, hi_x, hi_y = part.bounds
    for _ in range(1000):
        xy_2 = rng.uniform([lo_x, lo_y], [hi_x, hi_y])
        if part.contains(shapely.Point(xy_2)):
            return xy_2
    return np.asarray(part.representative_point().coords[0])


def write_synthetic_cache(folder: Path, seed: int, n_rooms: int, frames_per_room: int, width: int, height: int,
                          progress=None) -> Path:
    """Render a synthetic training set into `folder`: rgb_nhw3.npy (uint8), labels_nhw.npy (uint8),
    layout_nhw.npy (uint8, LabelledFrame.layout_hw), meta.json.

    An existing complete cache with the same parameters is kept as is. `progress` (tqdm-like, optional)
    is advanced once per frame. Returns `folder`.
    """
    folder = Path(folder)
    meta = {'seed': seed, 'n_rooms': n_rooms, 'frames_per_room': frames_per_room, 'width': width, 'height': height,
            'arrays': list(SYNTHETIC_CACHE_ARRAYS)}
    meta_path = folder / 'meta.json'
    if meta_path.is_file() and json.loads(meta_path.read_text()) == meta:
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    n = n_rooms * frames_per_room
    rgb_nhw3 = np.lib.format.open_memmap(folder / 'rgb_nhw3.npy', 'w+', np.uint8, (n, height, width, 3))
    labels_nhw = np.lib.format.open_memmap(folder / 'labels_nhw.npy', 'w+', np.uint8, (n, height, width))
    layout_nhw = np.lib.format.open_memmap(folder / 'layout_nhw.npy', 'w+', np.uint8, (n, height, width))
    for i, frame in enumerate(synthetic_frames(seed, n_rooms, frames_per_room, width, height)):
        rgb_nhw3[i] = frame.rgb_hw3
        labels_nhw[i] = frame.labels_hw
        layout_nhw[i] = frame.layout_hw
        if progress is not None:
            progress.update(1)
    for array in (rgb_nhw3, labels_nhw, layout_nhw):
        array.flush()
    meta_path.write_text(json.dumps(meta))
    return folder


def read_synthetic_cache(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb_nhw3, labels_nhw, layout_nhw), uint8, memory-mapped from a cache written by write_synthetic_cache."""
    folder = Path(folder)
    meta_path = folder / 'meta.json'
    if not meta_path.is_file() or json.loads(meta_path.read_text()).get('arrays') != list(SYNTHETIC_CACHE_ARRAYS):
        raise InputError(f'{folder} holds no complete synthetic cache of this version (meta.json missing or older): '
                         'run `perimeter train-seg` to render it')
    return tuple(np.load(folder / f'{name}.npy', mmap_mode='r') for name in SYNTHETIC_CACHE_ARRAYS)


def real_split_of(index: int, n_frames: int) -> str:
    """Split of frame `index` of a capture of `n_frames`: 'train' (even, first half), 'val' (odd, first
    half) or 'test' (second half)."""
    if index >= n_frames // 2:
        return 'test'
    return 'train' if index % 2 == 0 else 'val'


def pseudo_labelled_capture(fmt: str, folder: Path, width: int, height: int,
                            reference: GeometricReferenceConfig = GeometricReferenceConfig()
                            ) -> dict[str, list[LabelledFrame]]:
    """The frames of a real capture with geometric pseudo-labels, by split ('train', 'val', 'test').

    The geometric labeller runs over every frame in order (it tracks the floor and ceiling heights)
    on the sensor depth (see `geometric_reference`); pixels where it is not decisive are IGNORE_LABEL.
    Frames are resized to width x height: RGB with area averaging, labels and depth with nearest
    neighbours, K scaled to match. Each frame's layout_hw is the empty room's floor
    (`empty_floor_layout`) of the perimeter that the RGB-D pipeline (sensor depth, geometric labels)
    gives for the capture's first half, at the height of that half's floor pseudo-labels, and
    IGNORE_LABEL where the floor runs on beyond an edge no wall was seen on; the second half is
    held out, so it has no say in the room. Where the first half's walls give no perimeter (a
    corner seen from one side), layout_hw is None: not known.
    """
    frames = list(iter_capture(fmt, folder))
    segmenter = reference.segmenter()
    splits: dict[str, list[LabelledFrame]] = {s: [] for s in REAL_SPLITS}
    for i, frame in enumerate(frames):
        if frame.depth_hw is None:
            raise InputError(f'capture {folder} has a frame without depth: pseudo-labels need RGB-D')
        labels_hw, valid_hw = geometric_reference(segmenter, frame.depth_hw, frame.intrinsics.K_33,
                                                  frame.world_T_cam, reference)
        labels_hw = np.where(valid_hw, labels_hw, IGNORE_LABEL).astype(np.uint8)
        splits[real_split_of(i, len(frames))].append(LabelledFrame(
            cv2.resize(frame.rgb_hw3, (width, height), interpolation=cv2.INTER_AREA),
            cv2.resize(labels_hw, (width, height), interpolation=cv2.INTER_NEAREST),
            cv2.resize(frame.depth_hw, (width, height), interpolation=cv2.INTER_NEAREST),
            frame.intrinsics.scaled(width, height).K_33, frame.world_T_cam))
    outline = _room_outline(frames[:len(frames) // 2])
    if outline is None:
        return splits
    first_half = splits['train'] + splits['val']
    floor_z_m = reference_floor_z(*(np.stack([getattr(f, name) for f in first_half])
                                    for name in ('labels_hw', 'depth_hw', 'K_33', 'world_T_cam')))
    return {split: [replace(f, layout_hw=_layout(outline, Intrinsics.from_K(f.K_33, width, height), f.world_T_cam,
                                                 floor_z_m))
                    for f in split_frames]
            for split, split_frames in splits.items()}


def _room_outline(frames: list[PosedFrame]) -> tuple[np.ndarray, np.ndarray] | None:
    """The perimeter of RGB-D frames, (n, 2) corners and (n,) bool open edges, or None where their
    walls give none."""
    from ..pipeline import Pipeline, PipelineConfig     # the whole pipeline, only to label a capture
    pipeline = Pipeline(PipelineConfig(depth_source='sensor', labeller=LabellerConfig(segmenter='geometric')),
                        camera_depth=True)
    for frame in frames:
        pipeline.add(frame)
    try:
        estimate = pipeline.estimate(np.random.default_rng(0))
    except InputError:
        return None
    return np.asarray(estimate.polygon_n2), np.array([wall.open for wall in estimate.walls], bool)


def _layout(outline: tuple[np.ndarray, np.ndarray], intrinsics: Intrinsics, world_T_cam: np.ndarray,
            floor_z_m: float) -> np.ndarray:
    """(H, W) uint8 layout of one real frame: 1 floor, 0 not, IGNORE_LABEL beyond an open edge."""
    floor_hw, known_hw = empty_floor_layout(outline[0], intrinsics, world_T_cam, floor_z_m, outline[1])
    return np.where(known_hw, floor_hw, IGNORE_LABEL).astype(np.uint8)


def cached_pseudo_labels(cache_path: Path, fmt: str, folder: Path, width: int, height: int) -> dict[str, np.ndarray]:
    """Arrays of `pseudo_labelled_capture` kept in an .npz (labelling a capture takes minutes).

    Returns, for every split s: 's_rgb_nhw3' uint8, 's_labels_nhw' uint8 (IGNORE_LABEL = unscored),
    's_depth_mm_nhw' uint16 millimetres (0 = none), 's_K_n33' float64, 's_world_T_cam_n44' float64,
    's_layout_nhw' uint8 (LabelledFrame.layout_hw, IGNORE_LABEL = not known).
    A cache written by another version of the capture readers (`READER_VERSION`) or of these arrays
    (`PSEUDO_CACHE_VERSION`) is rebuilt.
    """
    cache_path = Path(cache_path)
    if cache_path.is_file():
        with np.load(cache_path) as cached:
            arrays = dict(cached)
        if int(arrays.pop('reader_version', -1)) == READER_VERSION \
                and int(arrays.pop('cache_version', -1)) == PSEUDO_CACHE_VERSION:
            return arrays
    arrays = {}
    for split, frames in pseudo_labelled_capture(fmt, folder, width, height).items():
        arrays[f'{split}_rgb_nhw3'] = np.stack([f.rgb_hw3 for f in frames]).reshape(-1, height, width, 3)
        arrays[f'{split}_labels_nhw'] = np.stack([f.labels_hw for f in frames]).reshape(-1, height, width)
        arrays[f'{split}_depth_mm_nhw'] = np.stack([np.clip(np.round(f.depth_hw * 1000.0), 0, 65535).astype(np.uint16)
                                                    for f in frames]).reshape(-1, height, width)
        arrays[f'{split}_K_n33'] = np.stack([f.K_33 for f in frames]).reshape(-1, 3, 3)
        arrays[f'{split}_world_T_cam_n44'] = np.stack([f.world_T_cam for f in frames]).reshape(-1, 4, 4)
        arrays[f'{split}_layout_nhw'] = np.stack([np.full((height, width), IGNORE_LABEL, np.uint8)
                                                  if f.layout_hw is None else f.layout_hw
                                                  for f in frames]).reshape(-1, height, width)
    cache_path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache_path, reader_version=np.int64(READER_VERSION), cache_version=np.int64(PSEUDO_CACHE_VERSION),
             **arrays)
    return arrays


@dataclass(frozen=True)
class AugmentConfig:
    """scale_range: image resize factor before cropping; crop_hw: training crop (pixels, padded with
    IGNORE_LABEL where the scaled image is smaller); p_flip: horizontal flip; p_photometric: chance of
    each photometric op, applied in a random order: contrast/brightness (factor ranges), colour gain
    (white balance), Gaussian noise (sigma range, grey levels), Gaussian blur (sigma range, pixels),
    gamma (exposure curve), motion blur (a line kernel of so many pixels at any angle), JPEG
    (quality range): what real cameras and their compression do to an image."""

    scale_range: tuple[float, float] = (0.6, 1.25)
    crop_hw: tuple[int, int] = (160, 224)
    p_flip: float = 0.5
    p_photometric: float = 0.5
    contrast_range: tuple[float, float] = (0.6, 1.4)
    brightness_range: tuple[float, float] = (-30.0, 30.0)
    colour_gain_range: tuple[float, float] = (0.85, 1.15)
    noise_sigma_range: tuple[float, float] = (2.0, 10.0)
    blur_sigma_range: tuple[float, float] = (0.3, 1.5)
    gamma_range: tuple[float, float] = (0.7, 1.4)
    motion_blur_px_range: tuple[int, int] = (3, 9)
    jpeg_quality_range: tuple[int, int] = (30, 95)


def augment(rgb_hw3: np.ndarray, labels_hw: np.ndarray, rng: np.random.Generator,
            config: AugmentConfig = AugmentConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Random geometric then photometric augmentation of one frame.

    Args:
        rgb_hw3: (H, W, 3) uint8 RGB.
        labels_hw: (H, W) uint8 labels (IGNORE_LABEL allowed), or (H, W, C) label maps (the classes
            and the floor layout), each moved as the image is.
    Returns:
        (crop_h, crop_w, 3) uint8 RGB and (crop_h, crop_w[, C]) uint8 labels, pixel-aligned.
    """
    h, w = labels_hw.shape[:2]
    scale = rng.uniform(*config.scale_range)
    size_wh = (max(1, round(w * scale)), max(1, round(h * scale)))
    rgb_hw3 = cv2.resize(rgb_hw3, size_wh, interpolation=cv2.INTER_LINEAR)
    labels_hw = cv2.resize(np.ascontiguousarray(labels_hw), size_wh, interpolation=cv2.INTER_NEAREST)
    rgb_hw3, labels_hw = _random_crop(rgb_hw3, labels_hw, config.crop_hw, rng)
    if rng.random() < config.p_flip:
        rgb_hw3, labels_hw = rgb_hw3[:, ::-1], labels_hw[:, ::-1]
    image_hw3 = rgb_hw3.astype(np.float32)
    for op in rng.permutation(7):
        if rng.random() >= config.p_photometric:
            continue
        if op == 0:
            mean = image_hw3.mean()
            image_hw3 = (image_hw3 - mean) * rng.uniform(*config.contrast_range) + mean \
                + rng.uniform(*config.brightness_range)
        elif op == 1:
            image_hw3 = image_hw3 * rng.uniform(*config.colour_gain_range, size=3).astype(np.float32)
        elif op == 2:
            image_hw3 = image_hw3 + rng.normal(0.0, rng.uniform(*config.noise_sigma_range),
                                               image_hw3.shape).astype(np.float32)
        elif op == 3:
            image_hw3 = cv2.GaussianBlur(image_hw3, (0, 0), rng.uniform(*config.blur_sigma_range))
        elif op == 4:
            image_hw3 = 255.0 * np.power(np.clip(image_hw3, 0, 255) / 255.0, rng.uniform(*config.gamma_range))
        elif op == 5:
            image_hw3 = cv2.filter2D(image_hw3, -1, _line_kernel(int(rng.integers(config.motion_blur_px_range[0],
                                                                                  config.motion_blur_px_range[1] + 1)),
                                                                 rng.uniform(0.0, np.pi)))
        else:
            quality = int(rng.integers(config.jpeg_quality_range[0], config.jpeg_quality_range[1] + 1))
            bgr_hw3 = np.ascontiguousarray(np.clip(image_hw3 + 0.5, 0, 255).astype(np.uint8)[..., ::-1])
            _, encoded = cv2.imencode('.jpg', bgr_hw3, [cv2.IMWRITE_JPEG_QUALITY, quality])
            image_hw3 = cv2.imdecode(encoded, cv2.IMREAD_COLOR)[..., ::-1].astype(np.float32)
    rgb_hw3 = np.clip(image_hw3 + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(rgb_hw3), np.ascontiguousarray(labels_hw)


def _line_kernel(length_px: int, angle_rad: float) -> np.ndarray:
    """(L, L) float32 kernel averaging along a line of length_px pixels through the centre (motion blur)."""
    kernel_ll = np.zeros((length_px, length_px), np.float32)
    c = (length_px - 1) / 2.0
    dx, dy = c * np.cos(angle_rad), c * np.sin(angle_rad)
    cv2.line(kernel_ll, (round(c - dx), round(c - dy)), (round(c + dx), round(c + dy)), 1.0)
    return kernel_ll / kernel_ll.sum()


def _random_crop(rgb_hw3: np.ndarray, labels_hw: np.ndarray, crop_hw: tuple[int, int],
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random crop_hw window; where the image is smaller it is padded (black RGB, IGNORE_LABEL)."""
    crop_h, crop_w = crop_hw
    h, w = labels_hw.shape[:2]
    out_rgb = np.zeros((crop_h, crop_w, 3), np.uint8)
    out_labels = np.full((crop_h, crop_w) + labels_hw.shape[2:], IGNORE_LABEL, np.uint8)
    y0, x0 = int(rng.integers(0, max(h - crop_h, 0) + 1)), int(rng.integers(0, max(w - crop_w, 0) + 1))
    oy, ox = int(rng.integers(0, max(crop_h - h, 0) + 1)), int(rng.integers(0, max(crop_w - w, 0) + 1))
    ch, cw = min(h, crop_h), min(w, crop_w)
    out_rgb[oy:oy + ch, ox:ox + cw] = rgb_hw3[y0:y0 + ch, x0:x0 + cw]
    out_labels[oy:oy + ch, ox:ox + cw] = labels_hw[y0:y0 + ch, x0:x0 + cw]
    return out_rgb, out_labels
