"""Synthetic training data of ClusterNet: the culled, subsampled wall clouds the perimeter stage clusters.

Each sample is one random room (`sample_floorplan`, random rotation) sampled as a wall cloud
(`sample_room_cloud`: Gaussian noise, cylindrical deletions, clutter, partitions), cut to the wall band, alpha-culled and subsampled to exactly `n_points` with the estimator's own public
functions and parameters, so that the network sees what `estimate_perimeter` hands a clusterer.
Sample `i` of a set is drawn from `np.random.default_rng(seed_i)` and is therefore reproducible.
A set has two parts: base clouds (seeds 0.., a random one of the seven original kinds each) and
extra clouds (seeds EXTRA_SEED_START.., kind EXTRA_KINDS[j % 6]: half 'chain' rooms of 10-16 walls,
half L, T and U rooms), which add the longer chains and the short notch walls the base mix has few of.
Normals are kept as labels of the loss only; they are never network inputs.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..errors import InputError
from ..perimeter.culling import alpha_cull, subsample_exactly
from ..perimeter.estimator import PerimeterConfig, wall_band
from ..synthetic.clouds import sample_room_cloud
from ..synthetic.rooms import sample_floorplan

# Bump when anything that changes the generated samples changes (sampling ranges, culling, layout).
# v2: extra chain / L / T / U clouds; regenerated with the two-scale culling of the estimator (the
# v1 cache had been made before that culling existed).
DATA_VERSION = 'clusternet-synth-v2'

TRAIN_SEEDS_END = 20_000        # training seeds are 0 .. TRAIN_SEEDS_END - 1
VAL_SEED_START = 20_000         # validation seeds are VAL_SEED_START + j (held-out benchmark: 100000+)
EXTRA_SEED_START = 40_000       # extra training clouds: EXTRA_SEED_START + j, j < EXTRA_SEEDS_PER_SET
EXTRA_VAL_SEED_START = 60_000   # extra validation clouds: EXTRA_VAL_SEED_START + j
EXTRA_SEEDS_PER_SET = 20_000
EXTRA_KINDS = ('chain', 'chain', 'chain', 'L', 'T', 'U')
CACHE_CHUNK = 1_000             # seeds per cache file


def extra_kind(seed: int) -> str:
    """Room kind of the extra cloud of `seed` (EXTRA_SEED_START.. or EXTRA_VAL_SEED_START..)."""
    return EXTRA_KINDS[(seed - EXTRA_SEED_START) % len(EXTRA_KINDS)]


@dataclass(frozen=True)
class SyntheticCloudConfig:
    """Randomisation of one training cloud.

    n_raw_points: points of the raw wall cloud before band / culling (the density only changes
    the culling slightly; 20k keeps generation fast). noise_range_m: Gaussian noise sigma drawn
    uniformly in this range (metres). max_cylinder_deletions: 0..max unseen cylinders.
    clutter_probability: chance of 1-4 furniture boxes. perimeter: culling parameters
    (band, voxel, alpha, d_cull, n_points), the estimator's defaults.
    """

    n_raw_points: int = 20_000
    noise_range_m: tuple[float, float] = (0.005, 0.04)
    max_cylinder_deletions: int = 6
    clutter_probability: float = 0.7
    interior_walls: bool = True
    perimeter: PerimeterConfig = field(default_factory=PerimeterConfig)

    def describe(self) -> str:
        """The parameters that define the data, for the manifest."""
        p = self.perimeter
        return (f'{DATA_VERSION}: base kinds random of 7, extra kinds {EXTRA_KINDS} cycled; '
                f'raw={self.n_raw_points} noise={self.noise_range_m} '
                f'cyl<={self.max_cylinder_deletions} clutter_p={self.clutter_probability} '
                f'partitions={self.interior_walls} band=({p.z_min_m},{p.z_max_m}) voxel={p.voxel_m} alpha={p.alpha_per_m}/{p.alpha_fine_per_m} d_cull={p.d_cull_m} n={p.n_points}')


@dataclass(frozen=True)
class ClusterDataset:
    """A set of culled clouds, all with n = n_points points.

    points_bn3: float32 (b, n, 3) positions in `map` (metres). normals_bn2: float32 (b, n, 2)
    horizontal unit normals (walls are vertical). wall_ids_bn: int16 (b, n) exterior edge index,
    -1 for partitions and clutter. seeds_b: int64 (b,) the seed of each cloud. data_version: DATA_VERSION.
    """

    points_bn3: np.ndarray
    normals_bn2: np.ndarray
    wall_ids_bn: np.ndarray
    seeds_b: np.ndarray
    data_version: str

    def __len__(self) -> int:
        return len(self.seeds_b)


def band_indices(points_n3: np.ndarray, config: PerimeterConfig) -> np.ndarray:
    """Indices (m,) of the points `wall_band` keeps, in order.

    `wall_band` selects by height only, so running it on rows (index, index, z) returns the kept
    rows' indices in its first column; the band rule stays the estimator's own.
    """
    index_n = np.arange(len(points_n3), dtype=np.float64)
    tagged_n3 = np.column_stack([index_n, index_n, points_n3[:, 2]])
    return wall_band(tagged_n3, config.z_min_m, config.z_max_m)[:, 0].astype(np.int64)


def culled_subsample(points_n3: np.ndarray, config: PerimeterConfig, rng: np.random.Generator) -> np.ndarray:
    """Indices (config.n_points,) of the points `estimate_perimeter` would hand its clusterer:
    wall band, alpha culling and exact subsampling with the estimator's functions and parameters.

    Args:
        points_n3: (n, 3) finite wall points in `map`, metres.
    """
    band_m = band_indices(points_n3, config)
    candidates_m = band_m
    if config.use_culling:
        culled = alpha_cull(points_n3[band_m, :2], alpha_per_m=config.alpha_per_m, d_cull_m=config.d_cull_m,
                            voxel_m=config.voxel_m, alpha_fine_per_m=config.alpha_fine_per_m)
        candidates_m = band_m[culled.keep_mask_n]
    return subsample_exactly(candidates_m, config.n_points, rng)


def sample_cluster_cloud(seed: int, config: SyntheticCloudConfig = SyntheticCloudConfig(), kind: str | None = None
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One culled training cloud of seed `seed` and room `kind` (None: a random original kind).

    Returns (points_n3 metres, normals_n2 unit, wall_ids_n) with n = config.perimeter.n_points.
    Raises InputError when the room leaves no point after culling (callers skip the seed).
    """
    rng = np.random.default_rng(seed)
    plan = sample_floorplan(rng, kind=kind, rotate=True)
    cloud = sample_room_cloud(plan, rng, n_points=config.n_raw_points,
                              noise_m=float(rng.uniform(*config.noise_range_m)),
                              n_cylinder_deletions=int(rng.integers(0, config.max_cylinder_deletions + 1)),
                              clutter=bool(rng.random() < config.clutter_probability),
                              interior_walls=config.interior_walls)
    keep_k = culled_subsample(cloud.points_n3, config.perimeter, rng)
    return cloud.points_n3[keep_k], cloud.normals_n3[keep_k, :2], cloud.wall_ids_n[keep_k]


def generate_dataset(seeds: Iterable[int], config: SyntheticCloudConfig = SyntheticCloudConfig(),
                     progress: Callable[[Iterable[int]], Iterable[int]] = iter,
                     kind_of: Callable[[int], str | None] = lambda seed: None) -> ClusterDataset:
    """The clouds of `seeds` (seeds whose room cannot be culled are skipped).

    progress: wraps the seed iterable (e.g. tqdm) to show progress. kind_of: the room kind of a
    seed (None: random), e.g. `extra_kind`.
    """
    points, normals, wall_ids, kept = [], [], [], []
    for seed in progress(list(seeds)):
        try:
            points_n3, normals_n2, wall_ids_n = sample_cluster_cloud(int(seed), config, kind_of(int(seed)))
        except InputError:
            continue
        points.append(points_n3.astype(np.float32))
        normals.append(normals_n2.astype(np.float32))
        wall_ids.append(wall_ids_n.astype(np.int16))
        kept.append(int(seed))
    if not kept:
        raise InputError('no usable cloud among the requested seeds: check the culling parameters')
    return ClusterDataset(np.stack(points), np.stack(normals), np.stack(wall_ids), np.array(kept, dtype=np.int64),
                          DATA_VERSION)


def save_dataset(path: Path, dataset: ClusterDataset) -> None:
    """Write `dataset` to an .npz at `path` (parent folders created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, data_version=np.array(dataset.data_version), **{k: v for k, v in asdict(dataset).items()
                                                                    if k != 'data_version'})


def load_dataset(path: Path) -> ClusterDataset:
    """Read a dataset written by `save_dataset`; raises InputError when it is of another DATA_VERSION."""
    with np.load(path) as data:
        version = str(data['data_version'])
        if version != DATA_VERSION:
            raise InputError(f'{path} holds data version {version!r}, this code makes {DATA_VERSION!r}: '
                             'delete the file to regenerate it')
        return ClusterDataset(data['points_bn3'], data['normals_bn2'], data['wall_ids_bn'], data['seeds_b'], version)


def cached_dataset(cache_dir: Path, name: str, seeds: range, config: SyntheticCloudConfig,
                   progress: Callable[[Iterable[int]], Iterable[int]] = iter,
                   kind_of: Callable[[int], str | None] = lambda seed: None) -> ClusterDataset:
    """The dataset of `seeds`, cached in chunks of CACHE_CHUNK seeds, each generated once as
    cache_dir/<name>-<version>-<first>-<stop>.npz (an interrupted generation keeps its chunks).
    Chunks are independent: several processes may fill one cache_dir at once (the last writer of a
    chunk wins; both wrote the same clouds)."""
    chunks = []
    for start in range(seeds.start, seeds.stop, CACHE_CHUNK):
        chunk_seeds = range(start, min(start + CACHE_CHUNK, seeds.stop))
        path = cache_dir / f'{name}-{DATA_VERSION}-{chunk_seeds.start}-{chunk_seeds.stop}.npz'
        if not path.exists():
            save_dataset(path, generate_dataset(chunk_seeds, config, progress, kind_of))
        chunks.append(load_dataset(path))
    return concatenate_datasets(chunks)


def concatenate_datasets(parts: list[ClusterDataset]) -> ClusterDataset:
    """One dataset of the clouds of `parts`, in order (all of n_points points)."""
    return ClusterDataset(*(np.concatenate([getattr(c, f) for c in parts]) for f in
                            ('points_bn3', 'normals_bn2', 'wall_ids_bn', 'seeds_b')), DATA_VERSION)


def training_sets(cache_dir: Path, n_train: int, n_extra_train: int, n_val: int, n_extra_val: int,
                  config: SyntheticCloudConfig, progress: Callable[[Iterable[int]], Iterable[int]] = iter
                  ) -> tuple[ClusterDataset, ClusterDataset]:
    """(train, val): n_train base clouds (seeds 0..) then n_extra_train extra clouds (seeds
    EXTRA_SEED_START..), and n_val base (VAL_SEED_START..) then n_extra_val extra validation clouds
    (EXTRA_VAL_SEED_START..), all cached in cache_dir."""
    if max(n_extra_train, n_extra_val) > EXTRA_SEEDS_PER_SET or n_train > TRAIN_SEEDS_END:
        raise InputError(f'at most {TRAIN_SEEDS_END} base and {EXTRA_SEEDS_PER_SET} extra clouds per set keep the '
                         f'training, validation and benchmark seeds disjoint; got {n_train}, {n_extra_train}, '
                         f'{n_extra_val}')
    sets = []
    for name, base, extra_start, n_extra in (('train', range(0, n_train), EXTRA_SEED_START, n_extra_train),
                                             ('val', range(VAL_SEED_START, VAL_SEED_START + n_val),
                                              EXTRA_VAL_SEED_START, n_extra_val)):
        parts = [cached_dataset(cache_dir, name, base, config, progress)]
        if n_extra > 0:
            parts.append(cached_dataset(cache_dir, f'{name}-extra', range(extra_start, extra_start + n_extra), config,
                                        progress, extra_kind))
        sets.append(concatenate_datasets(parts))
    return sets[0], sets[1]
