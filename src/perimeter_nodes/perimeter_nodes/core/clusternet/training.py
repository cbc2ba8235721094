"""Training of ClusterNet on synthetic rooms: resumable, deterministic by seed, logged.

Step s draws the batch of global sample positions s*b .. s*b+b-1; position p is sample
perm_e[p mod n] of epoch e = p // n, with perm_e a permutation seeded by (seed, e), and each
cloud is randomly rotated about z and mirrored with a generator seeded by (seed, s). Nothing
depends on how often the run was interrupted: a resumed run takes the same steps as an
uninterrupted one. Checkpoints (model, optimiser, schedule, step, history) are written to
run_dir/last.ckpt every `val_every` steps; the weights with the lowest validation loss go to
run_dir/best.ckpt. `export_best` strips best.ckpt to the weights and writes the shipped model
and its manifest. A fine-tune starts from the weights file `init_from` (e.g. the shipped
models/clusternet.pt) instead of a random initialisation; it resumes like any run.
"""
from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..training import RunCheckpoint, learning_rate, set_learning_rate
from ..weights import load_checkpoint, write_model_files
from .clusterer import split_contiguous
from .clusternet import ClusterNet, labels_from_logits, normalise_points
from .data import (EXTRA_SEED_START, EXTRA_VAL_SEED_START, VAL_SEED_START, TRAIN_SEEDS_END, ClusterDataset,
                   SyntheticCloudConfig, training_sets)
from .loss import clusternet_loss
from .quality import ClusteringQuality, clustering_quality
from .weights import MANIFEST_FILE, MODEL_FILE, sha256_of


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters. n_train clouds use seeds 0..n_train-1, n_val clouds VAL_SEED_START+j;
    n_extra_train / n_extra_val extra clouds (chain, L, T, U rooms; see data.EXTRA_KINDS) are added.
    init_from: weights file (state dict) to fine-tune from; None: random initialisation.

    steps: optimiser steps of batch_size clouds, each a random subset of train_points of the
    cloud's n points (PointNet has no neighbourhood features, so a sparser subset of the same
    walls is the same task at a lower cost; validation and inference use all n).
    lr: Adam learning rate, cosine-decayed to 0 after a linear warm-up of warmup_steps.
    n_clusters: k. beta: weight of L_reg. cap_m: D saturation (metres).
    bf16: forward passes under bfloat16 autocast (weights, optimiser and loss stay float32;
    about 2x faster on CPUs with AMX / AVX512-BF16, as the shipped clusterer runs).
    val_every: steps between validations / checkpoints, on val_subset clouds spread evenly over the
    validation set (base and extra alike).
    """

    n_train: int = 10_000
    n_val: int = 1_000
    steps: int = 1_600
    batch_size: int = 8
    lr: float = 1e-3
    warmup_steps: int = 50
    n_clusters: int = 16
    beta: float = 1.0
    cap_m: float = 1.0
    seed: int = 0
    train_points: int = 640
    bf16: bool = True
    val_every: int = 150
    val_subset: int = 100
    n_extra_train: int = 0
    n_extra_val: int = 0
    init_from: str | None = None

    def __post_init__(self) -> None:
        if not 0 < self.n_train <= TRAIN_SEEDS_END or self.n_val <= 0:
            raise ConfigError(f'n_train must be in 1..{TRAIN_SEEDS_END} (training seeds stay disjoint from validation '
                              f'and benchmark seeds) and n_val > 0; got {self.n_train}, {self.n_val}')
        if min(self.steps, self.batch_size, self.lr, self.val_every, self.val_subset, self.train_points - 1) <= 0:
            raise ConfigError('steps, batch_size, lr, val_every and val_subset must be positive, train_points >= 2')


@dataclass(frozen=True)
class Validation:
    """Validation of a model: mean loss terms, and clustering quality of the raw network labels
    and of the labels the clusterer hands the perimeter stage (split into contiguous runs)."""

    n_clouds: int
    loss: float
    cluster_loss: float
    reg_loss: float
    raw: ClusteringQuality
    split: ClusteringQuality


def _augment(dataset: ClusterDataset, index_b: np.ndarray, n_points: int, rng: np.random.Generator
             ) -> tuple[torch.Tensor, torch.Tensor]:
    """Batch (points_bn3 metres with z = 0, normals_bn3) of random n_points-subsets of the clouds,
    rotated about z by a uniform angle and mirrored in x with probability 1/2, per cloud."""
    n_total = dataset.points_bn3.shape[1]
    subset_bn = np.stack([rng.choice(n_total, size=min(n_points, n_total), replace=False) for _ in index_b])
    points_bn2 = dataset.points_bn3[index_b[:, None], subset_bn, :2].astype(np.float64)
    normals_bn2 = dataset.normals_bn2[index_b[:, None], subset_bn].astype(np.float64)
    angle_b = rng.uniform(0.0, 2.0 * np.pi, len(index_b))
    c_b, s_b = np.cos(angle_b), np.sin(angle_b)
    mirror_b = np.where(rng.random(len(index_b)) < 0.5, -1.0, 1.0)
    R_b22 = np.stack([np.stack([c_b * mirror_b, -s_b], axis=1), np.stack([s_b * mirror_b, c_b], axis=1)], axis=1)
    points_bn2 = points_bn2 @ R_b22.transpose(0, 2, 1)
    normals_bn2 = normals_bn2 @ R_b22.transpose(0, 2, 1)
    pad = ((0, 0), (0, 0), (0, 1))
    return (torch.from_numpy(np.pad(points_bn2, pad)).float(), torch.from_numpy(np.pad(normals_bn2, pad)).float())


def _batch_indices(step: int, batch_size: int, n_train: int, seed: int) -> np.ndarray:
    """Sample indices of step `step` (see the module docstring)."""
    positions_b = step * batch_size + np.arange(batch_size)
    epoch_b, offset_b = positions_b // n_train, positions_b % n_train
    perms = {int(e): np.random.default_rng([seed, int(e)]).permutation(n_train) for e in np.unique(epoch_b)}
    return np.array([perms[int(e)][o] for e, o in zip(epoch_b, offset_b)])


def _learning_rate(step: int, config: TrainConfig) -> float:
    return learning_rate(step, config.steps, config.lr, config.warmup_steps, 'cosine')


def validate(model: ClusterNet, dataset: ClusterDataset, n_clouds: int, config: TrainConfig, device: str,
             gap_m: float = 0.4, min_points: int = 10) -> Validation:
    """Loss and clustering quality of `model` on n_clouds clouds of `dataset` spread evenly over it
    (all of them when n_clouds >= its size; no augmentation)."""
    model.eval()
    n_clouds = min(n_clouds, len(dataset))
    clouds_c = np.unique(np.linspace(0, len(dataset) - 1, n_clouds).round().astype(np.int64))
    totals = np.zeros(3)
    raw_labels, split_labels = [], []
    with torch.inference_mode():
        for start in range(0, len(clouds_c), config.batch_size):
            index_b = clouds_c[start:start + config.batch_size]
            pad = ((0, 0), (0, 0), (0, 1))
            points_bn3 = torch.from_numpy(np.pad(dataset.points_bn3[index_b, :, :2], pad)).to(device)
            normals_bn3 = torch.from_numpy(np.pad(dataset.normals_bn2[index_b], pad)).to(device)
            with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=config.bf16):
                logits_bnc = model(normalise_points(points_bn3[:, :, :2])).float()
            loss = clusternet_loss(logits_bnc, points_bn3, normals_bn3, config.beta, config.cap_m)
            totals += len(index_b) * np.array([loss.total.item(), loss.cluster.item(), loss.reg.item()])
            for b, index in enumerate(index_b):
                labels_n = labels_from_logits(logits_bnc[b])
                raw_labels.append(labels_n)
                split_labels.append(split_contiguous(dataset.points_bn3[index, :, :2].astype(np.float64), labels_n,
                                                     gap_m, min_points))
    wall_ids = [dataset.wall_ids_bn[i] for i in clouds_c]
    loss_mean = totals / len(clouds_c)
    return Validation(len(clouds_c), float(loss_mean[0]), float(loss_mean[1]), float(loss_mean[2]),
                      clustering_quality(raw_labels, wall_ids), clustering_quality(split_labels, wall_ids))


def _datasets(config: TrainConfig, cache_dir: Path, progress: Callable) -> tuple[ClusterDataset, ClusterDataset]:
    return training_sets(cache_dir, config.n_train, config.n_extra_train, config.n_val, config.n_extra_val,
                         SyntheticCloudConfig(), progress)


def _initial_weights(model: ClusterNet, config: TrainConfig, device: str) -> None:
    """Load config.init_from into `model` (fine-tune); nothing when it is None."""
    if config.init_from is None:
        return
    path = Path(config.init_from)
    if not path.is_file():
        raise InputError(f'--init-from {path} does not exist: '
                         'give a ClusterNet weights file such as models/clusternet.pt')
    try:
        model.load_state_dict(torch.load(path, map_location=device, weights_only=True))
    except (RuntimeError, ValueError, KeyError, EOFError) as err:
        raise InputError(f'--init-from {path} is not a ClusterNet state dict with n_clusters={config.n_clusters} '
                         f'({err}): give the weights of the same architecture') from err


def train(config: TrainConfig, run_dir: Path, command: str, device: str,
          progress: Callable, log: Callable[[str], None] = print) -> Validation | None:
    """Train (or resume) in run_dir; returns the last validation (None when already finished).

    progress(total, initial) -> a tqdm-like bar with update(n) and set_postfix(**kw); it also wraps
    data generation when called with an iterable. command: recorded in the checkpoints.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    train_set, val_set = _datasets(config, run_dir / 'data', progress)
    torch.manual_seed(config.seed)
    model = ClusterNet(config.n_clusters).to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    step, best_loss, history = 0, math.inf, []
    last = RunCheckpoint(run_dir / 'last.ckpt', repr(asdict(config)))
    state = last.resume(model, optimiser, device)
    if state is not None:
        step, best_loss, history = state['step'], state['best_loss'], state['history']
        init_record = state.get('init_record', {})
        log(f'resumed from {last.path} at step {step}')
    else:
        _initial_weights(model, config, device)
        init_record = _init_record(config)
    if step >= config.steps:
        return None
    bar = progress(total=config.steps, initial=step)
    validation = None
    start_time = time.perf_counter()
    while step < config.steps:
        model.train()
        set_learning_rate(optimiser, _learning_rate(step, config))
        index_b = _batch_indices(step, config.batch_size, len(train_set), config.seed)
        points_bn3, normals_bn3 = (t.to(device) for t in
                                   _augment(train_set, index_b, config.train_points,
                                            np.random.default_rng([config.seed, 1, step])))
        with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=config.bf16):
            logits_bnc = model(normalise_points(points_bn3[:, :, :2])).float()
        loss = clusternet_loss(logits_bnc, points_bn3, normals_bn3, config.beta, config.cap_m)
        optimiser.zero_grad(set_to_none=True)
        loss.total.backward()
        optimiser.step()
        step += 1
        bar.update(1)
        bar.set_postfix(loss=f'{loss.total.item():.4f}', cluster=f'{loss.cluster.item():.4f}',
                        reg=f'{loss.reg.item():.3f}')
        if step % config.val_every == 0 or step == config.steps:
            validation = validate(model, val_set, config.val_subset, config, device)
            record = {'step': step, 'train_loss': loss.total.item(), 'lr': _learning_rate(step - 1, config),
                      'elapsed_s': round(time.perf_counter() - start_time, 1), **_validation_dict(validation)}
            history.append(record)
            log(json.dumps(record))
            state = {'step': step, 'best_loss': min(best_loss, validation.loss), 'history': history,
                     'config': asdict(config), 'command': command, 'init_record': init_record}
            if validation.loss < best_loss:
                best_loss = validation.loss
                RunCheckpoint(run_dir / 'best.ckpt', last.key).save(model, optimiser, **state)
            last.save(model, optimiser, **state)
    bar.close()
    return validation


def _init_record(config: TrainConfig) -> dict:
    """Manifest entries of a fine-tune: the starting weights' sha256 and, from the manifest beside
    them, the commands that trained them (so the manifest lists every command, in order). Taken
    when training starts, before the starting weights could be replaced by the new ones."""
    if config.init_from is None:
        return {}
    path = Path(config.init_from)
    record = {'init_from': {'file': str(path), 'sha256': sha256_of(path)}}
    manifest_path = path.with_name(MANIFEST_FILE)
    if manifest_path.is_file():
        earlier = json.loads(manifest_path.read_text())
        record['init_from'].update({k: earlier[k] for k in ('training_commands', 'training_command', 'data_version',
                                                            'validation') if k in earlier})
    return record


def _commands(state: dict) -> list[str]:
    """Every command that made a checkpoint's weights, in order: its starting weights' ones, then its own."""
    earlier = state.get('init_record', {}).get('init_from', {})
    return [*earlier.get('training_commands', [earlier['training_command']] if 'training_command' in earlier else []),
            state['command']]


def _seed_span(start: int, n: int) -> list[int]:
    """[first, last] seed of n seeds from start, [] when n is 0."""
    return [start, start + n - 1] if n > 0 else []


def _rounded(value, digits: int = 5):
    """`value` with every float in it (nested dicts included) rounded, for logs and the manifest."""
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    return round(value, digits) if isinstance(value, float) else value


def _validation_dict(validation: Validation) -> dict:
    return _rounded(asdict(validation))


def export_best(run_dir: Path, models_dir: Path, device: str, log: Callable[[str], None] = print) -> dict:
    """Write models_dir/clusternet.pt (weights only) of run_dir/best.ckpt and its manifest, with the
    validation on all n_val validation clouds. Returns the manifest."""
    best_path = run_dir / 'best.ckpt'
    if not best_path.exists():
        raise InputError(f'{best_path} does not exist: train first (perimeter train-clusternet --run-dir {run_dir})')
    state = load_checkpoint(best_path, device)
    config = TrainConfig(**state['config'])
    model = ClusterNet(config.n_clusters).to(device)
    model.load_state_dict(state['model'])
    _, val_set = _datasets(config, run_dir / 'data', iter)
    validation = validate(model, val_set, len(val_set), config, device)
    weights_path = Path(models_dir) / MODEL_FILE
    weights = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    manifest = write_model_files(weights_path, weights, {
        'model': 'ClusterNet (DeepPerimeter): PointNet 3-64-128-1024 + global concat, head 256-128-128-128, k+1 out',
        'n_clusters': config.n_clusters, 'input': 'culled subsampled wall XY, centred, / max radius, z channel 0',
        'training_command': state['command'], 'training_commands': _commands(state),
        'seed': config.seed, 'train_config': asdict(config),
        'train_seeds': [0, config.n_train - 1], 'val_seeds': [VAL_SEED_START, VAL_SEED_START + config.n_val - 1],
        'extra_train_seeds': _seed_span(EXTRA_SEED_START, config.n_extra_train),
        'extra_val_seeds': _seed_span(EXTRA_VAL_SEED_START, config.n_extra_val),
        **state.get('init_record', {}),
        'data_version': SyntheticCloudConfig().describe(), 'best_step': state['step'],
        'steps_planned': config.steps, 'validation': _validation_dict(validation),
        'history': state['history'], 'torch': torch.__version__, 'python': platform.python_version(),
    })
    log(f'exported step {state["step"]} to {weights_path} ({manifest["size_bytes"]} bytes, '
        f'sha256 {manifest["sha256"]})')
    return manifest
