"""Training data of the depth network: keyframes of synthetic camera sequences with their stereo
neighbours and exact depth.

Each room of `core.synthetic` is walked by its camera path exactly as the `mvs_depth` node would
see it: keyframes and their neighbours chosen by the stereo stage (`core.depth.stereo.StereoDepth`)
with the node's `NeighbourConfig`, the previous keyframe's rendered median depth as the scene depth. Only the frames that take part are rendered. A sample holds the
reference RGB, up to `max_neighbours` neighbour grey images, all poses, the working-resolution K and
the rendered depth, at the working resolution; cost volumes are built when batches are drawn, so a
sample can be used with any subset of its neighbours.

Cache layout (one folder): `rgb_nhw3.npy` uint8, `gray_nmhw.npy` uint8 (neighbour slots beyond
n_neighbours are 0), `poses_nm44.npy` float64 (slot 0 = reference), `K_n33.npy`, `depth_nhw.npy`
float32 metres (0 = no surface), `n_neighbours_n.npy`, `meta.json` (what generated it).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..synthetic.sequence import SynthConfig, generate
from ..types import PosedFrame
from .classical import working_intrinsics
from .keyframes import NeighbourConfig
from .stereo import StereoConfig, StereoDepth

DATA_VERSION = 'mvs-synth-v1'
_ARRAYS = ('rgb_nhw3', 'gray_nmhw', 'poses_nm44', 'K_n33', 'depth_nhw', 'n_neighbours_n')


@dataclass(frozen=True)
class SampleConfig:
    """How samples are drawn from a room sequence (defaults: the mvs_depth node's, except at most 4
    neighbours per sample, as the shipped network was trained)."""

    n_frames: int = 240
    working_width: int = 160
    keyframe_min_translation_m: float = 0.05
    keyframe_min_rotation_deg: float = 3.0
    neighbours: NeighbourConfig = field(default_factory=lambda: NeighbourConfig(max_neighbours=4))


def _no_estimator(ref: PosedFrame, neighbours: list) -> None:
    raise AssertionError('training samples take the rendered depth; nothing is estimated')


def room_samples(seed: int, config: SampleConfig = SampleConfig()) -> dict[str, np.ndarray]:
    """The samples of one random synthetic room (seed), as arrays with the cache's names."""
    sequence = generate(SynthConfig(seed=seed, n_frames=config.n_frames))
    working = working_intrinsics(sequence.intrinsics, int(config.working_width))
    size_wh = (working.width, working.height)
    rendered: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def view(index: int) -> tuple[np.ndarray, np.ndarray]:
        if index not in rendered:
            frame = sequence.render_frame(index)
            rgb_hw3 = cv2.resize(frame.rgb_hw3, size_wh, interpolation=cv2.INTER_AREA)
            depth_hw = cv2.resize(frame.depth_hw, size_wh, interpolation=cv2.INTER_NEAREST)
            rendered[index] = (rgb_hw3, depth_hw)
        return rendered[index]

    stereo = StereoDepth(StereoConfig(neighbours=config.neighbours, consistency=None,
                                      keyframe_min_translation_m=config.keyframe_min_translation_m,
                                      keyframe_min_rotation_deg=config.keyframe_min_rotation_deg),
                         estimator=_no_estimator)
    m = int(config.neighbours.max_neighbours) + 1
    out: dict[str, list] = {name: [] for name in _ARRAYS}
    for index, world_T_cam in enumerate(sequence.poses_n44):
        frame = PosedFrame(index, None, sequence.intrinsics, world_T_cam)      # poses only: rendered on demand
        neighbours = stereo.select(frame)
        if not neighbours:
            continue
        rgb_hw3, depth_hw = view(index)
        stereo.accept(world_T_cam, depth_hw)        # the exact depth stands in for an estimate
        gray_mhw = np.zeros((m - 1, working.height, working.width), np.uint8)
        poses_m44 = np.tile(np.eye(4), (m, 1, 1))
        poses_m44[0] = world_T_cam
        for slot, neighbour in enumerate(neighbours):
            gray_mhw[slot] = cv2.cvtColor(view(int(neighbour.stamp_ns))[0], cv2.COLOR_RGB2GRAY)
            poses_m44[slot + 1] = neighbour.world_T_cam
        for name, value in zip(_ARRAYS, (rgb_hw3, gray_mhw, poses_m44, working.K_33, depth_hw, len(neighbours))):
            out[name].append(value)
    if not out['rgb_nhw3']:
        raise InputError(f'synthetic room {seed} gave no keyframe with a neighbour: lengthen n_frames')
    return {name: np.stack(values) for name, values in out.items()}


def _room_samples_star(args: tuple[int, SampleConfig]) -> dict[str, np.ndarray]:
    return room_samples(*args)


def write_cache(folder: Path, seeds: list[int], config: SampleConfig = SampleConfig(), workers: int = 1,
                progress=None) -> Path:
    """Render the samples of rooms `seeds` into `folder` (skipped when a cache of the same content is there)."""
    folder = Path(folder)
    meta = {'data_version': DATA_VERSION, 'seeds': [int(seeds[0]), int(seeds[-1])], 'n_rooms': len(seeds),
            'config': asdict(config)}
    meta_path = folder / 'meta.json'
    if meta_path.is_file() and json.loads(meta_path.read_text()).get('request') == meta:
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    parts: list[dict[str, np.ndarray]] = []
    jobs = [(int(seed), config) for seed in seeds]
    if workers > 1:
        import multiprocessing
        with multiprocessing.get_context('spawn').Pool(workers) as pool:
            for part in pool.imap(_room_samples_star, jobs):
                parts.append(part)
                if progress is not None:
                    progress.update(1)
    else:
        for job in jobs:
            parts.append(_room_samples_star(job))
            if progress is not None:
                progress.update(1)
    for name in _ARRAYS:
        np.save(folder / f'{name}.npy', np.concatenate([p[name] for p in parts]))
    meta_path.write_text(json.dumps({'request': meta, 'n_samples': int(sum(len(p['rgb_nhw3']) for p in parts))},
                                    indent=1))
    return folder


def read_cache(folder: Path, mmap: bool = False) -> dict[str, np.ndarray]:
    """The arrays of a cache written by `write_cache`, read into memory (about 0.2 MB a sample; training
    draws samples at random, which from a memory map means a disk read each) or memory-mapped."""
    folder = Path(folder)
    missing = [name for name in _ARRAYS if not (folder / f'{name}.npy').is_file()]
    if missing:
        raise InputError(f'depth training cache {folder} lacks {missing}: delete the folder and rerun '
                         '`perimeter train-depth` to rebuild it')
    return {name: np.load(folder / f'{name}.npy', mmap_mode='r' if mmap else None) for name in _ARRAYS}
