"""Training of ClusterNet on synthetic rooms: resumable, deterministic by seed, logged.

Step s draws the batch of global sample positions s*b .. s*b+b-1; position p is sample
perm_e[p mod n] of epoch e = p // n, with perm_e a permutation seeded by (seed, e), and each
cloud is randomly rotated about z and mirrored with a generator seeded by (seed, s). Nothing
depends on how often the run was interrupted: a resumed run takes the same steps as an
uninterrupted one. Checkpoints (model, optimiser, schedule, step, history) are written to
run_dir/last.ckpt every `val_every` steps; the weights with the lowest validation loss go to
run_dir/best.ckpt. `export_best` strips best.ckpt to the weights and writes the shipped model
and its manifest.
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
from .clusterer import split_contiguous
from .clusternet import ClusterNet, labels_from_logits, normalise_points
from .data import VAL_SEED_START, TRAIN_SEEDS_END, ClusterDataset, SyntheticCloudConfig, cached_dataset
from .loss import clusternet_loss
from .quality import ClusteringQuality, clustering_quality
from .weights import MANIFEST_FILE, MODEL_FILE, sha256_of


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters. n_train clouds use seeds 0..n_train-1, n_val clouds VAL_SEED_START+j.

    steps: optimiser steps of batch_size clouds, each a random subset of train_points of the
    cloud's n points (PointNet has no neighbourhood features, so a sparser subset of the same
    walls is the same task at a lower cost; validation and inference use all n).
    lr: Adam learning rate, cosine-decayed to 0 after a linear warm-up of warmup_steps.
    n_clusters: k. beta: weight of L_reg. cap_m: D saturation (metres).
    bf16: forward passes under bfloat16 autocast (weights, optimiser and loss stay float32;
    about 2x faster on CPUs with AMX / AVX512-BF16, as the shipped clusterer runs).
    val_every: steps between validations / checkpoints, on the first val_subset clouds.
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
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
    return config.lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def validate(model: ClusterNet, dataset: ClusterDataset, n_clouds: int, config: TrainConfig, device: str,
             gap_m: float = 0.4, min_points: int = 10) -> Validation:
    """Loss and clustering quality of `model` on the first n_clouds clouds of `dataset` (no augmentation)."""
    model.eval()
    n_clouds = min(n_clouds, len(dataset))
    totals = np.zeros(3)
    raw_labels, split_labels = [], []
    with torch.inference_mode():
        for start in range(0, n_clouds, config.batch_size):
            index_b = np.arange(start, min(start + config.batch_size, n_clouds))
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
    wall_ids = [dataset.wall_ids_bn[i] for i in range(n_clouds)]
    loss_mean = totals / n_clouds
    return Validation(n_clouds, float(loss_mean[0]), float(loss_mean[1]), float(loss_mean[2]),
                      clustering_quality(raw_labels, wall_ids), clustering_quality(split_labels, wall_ids))


def _datasets(config: TrainConfig, cache_dir: Path, progress: Callable) -> tuple[ClusterDataset, ClusterDataset]:
    data_config = SyntheticCloudConfig()
    val = cached_dataset(cache_dir, 'val', range(VAL_SEED_START, VAL_SEED_START + config.n_val), data_config, progress)
    train = cached_dataset(cache_dir, 'train', range(0, config.n_train), data_config, progress)
    return train, val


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
    last_path = run_dir / 'last.ckpt'
    if last_path.exists():
        state = torch.load(last_path, map_location=device, weights_only=False)
        if state['config'] != asdict(config):
            raise ConfigError(f'{last_path} was trained with {state["config"]}, not {asdict(config)}: '
                              'resume with the same options or use another --run-dir')
        model.load_state_dict(state['model'])
        optimiser.load_state_dict(state['optimiser'])
        step, best_loss, history = state['step'], state['best_loss'], state['history']
        log(f'resumed from {last_path} at step {step}')
    if step >= config.steps:
        return None
    bar = progress(total=config.steps, initial=step)
    validation = None
    start_time = time.perf_counter()
    while step < config.steps:
        model.train()
        for group in optimiser.param_groups:
            group['lr'] = _learning_rate(step, config)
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
            state = {'model': model.state_dict(), 'optimiser': optimiser.state_dict(), 'step': step,
                     'best_loss': min(best_loss, validation.loss), 'history': history, 'config': asdict(config),
                     'command': command}
            if validation.loss < best_loss:
                best_loss = validation.loss
                torch.save(state, run_dir / 'best.ckpt')
            torch.save(state, last_path)
    bar.close()
    return validation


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
    state = torch.load(best_path, map_location=device, weights_only=False)
    config = TrainConfig(**state['config'])
    model = ClusterNet(config.n_clusters).to(device)
    model.load_state_dict(state['model'])
    _, val_set = _datasets(config, run_dir / 'data', iter)
    validation = validate(model, val_set, config.n_val, config, device)
    models_dir.mkdir(parents=True, exist_ok=True)
    weights_path = models_dir / MODEL_FILE
    torch.save({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, weights_path)
    manifest = {
        'model': 'ClusterNet (DeepPerimeter): PointNet 3-64-128-1024 + global concat, head 256-128-128-128, k+1 out',
        'file': MODEL_FILE, 'sha256': sha256_of(weights_path), 'size_bytes': weights_path.stat().st_size,
        'n_clusters': config.n_clusters, 'input': 'culled subsampled wall XY, centred, / max radius, z channel 0',
        'training_command': state['command'], 'seed': config.seed, 'train_config': asdict(config),
        'train_seeds': [0, config.n_train - 1], 'val_seeds': [VAL_SEED_START, VAL_SEED_START + config.n_val - 1],
        'data_version': SyntheticCloudConfig().describe(), 'best_step': state['step'],
        'steps_planned': config.steps, 'validation': _validation_dict(validation),
        'history': state['history'], 'torch': torch.__version__, 'python': platform.python_version(),
    }
    (models_dir / MANIFEST_FILE).write_text(json.dumps(manifest, indent=1) + '\n')
    log(f'exported step {state["step"]} to {weights_path} ({manifest["size_bytes"]} bytes, '
        f'sha256 {manifest["sha256"]})')
    return manifest
