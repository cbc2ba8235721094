"""Training the depth network on synthetic keyframes (`network_data`), resumable and deterministic by seed.

Each batch draws random samples, keeps a random non-empty subset of each sample's neighbours (so the
network works with 1, 2 or all of them), builds their cost volumes, and mirrors half of them
horizontally (image, cost volume and depth together: a mirrored room). Loss: L1 of log depth at the
four output scales (MVDepthNet's multi-scale supervision) plus the Laplace negative log-likelihood
of the full-resolution error under the predicted scale b (trains the confidence; the error is
detached there so the uncertainty head does not excuse the depth). AdamW, linear warm-up, cosine
decay, bf16 autocast on CPUs that have it. The batch of step s depends only on (seed, s), so a
resumed run draws the same batches as an uninterrupted one. The model with the lowest validation
Rel is exported with its manifest.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import ConfigError
from ..training import RunCheckpoint, learning_rate, set_learning_rate, training_device
from ..weights import save_model
from .cost_volume import build_cost_volume, inverse_depth_planes
from .evaluation import EVAL_MAX_DEPTH_M, EVAL_MIN_DEPTH_M
from .network import MVDepthNet, MVDepthNetConfig, NetworkDepthConfig, network_inputs, normalize_rgb
from .network_data import DATA_VERSION, SampleConfig, read_cache, write_cache

# Seeds of the synthetic rooms: training, validation (model selection), test (benchmarks only).
TRAIN_SEED, VAL_SEED, TEST_SEED = 30_000, 31_000, 32_000


@dataclass(frozen=True)
class DepthTrainConfig:
    """run_dir: caches and checkpoints; n_train_rooms / n_val_rooms: synthetic rooms rendered (each gives
    ~100 keyframes of its frames_per_room-frame camera path); steps, batch_size, lr, warmup_steps:
    optimisation; val_every: steps between validations (and checkpoints); val_samples: validation
    keyframes scored; threads: torch CPU threads;
    workers: processes rendering the caches; bf16: autocast where the CPU supports it; device: 'auto'
    (CUDA when present, else CPU), 'cpu' or 'cuda'."""

    run_dir: str = 'runs/depth'
    n_train_rooms: int = 80
    n_val_rooms: int = 6
    frames_per_room: int = 240
    steps: int = 6000
    batch_size: int = 8
    lr: float = 1e-3
    warmup_steps: int = 100
    val_every: int = 500
    val_samples: int = 120
    seed: int = 0
    threads: int = 1
    workers: int = 1
    bf16: bool = True
    device: str = 'auto'
    base_channels: int = 32
    working_width: int = 160
    nll_weight: float = 0.2

    def __post_init__(self) -> None:
        if min(self.n_train_rooms, self.n_val_rooms, self.steps, self.batch_size, self.val_every, self.val_samples,
               self.threads, self.workers) < 1 or not self.lr > 0:
            raise ConfigError(f'depth training config {self}: counts must be >= 1 and lr > 0')


def _learning_rate(config: DepthTrainConfig, step: int) -> float:
    return learning_rate(step, config.steps, config.lr, config.warmup_steps, 'cosine')


def _config_key(config: DepthTrainConfig) -> str:
    """What a resumed run must share with the one that wrote the checkpoint (steps, validation
    cadence, threads, workers and device may change)."""
    keys = {k: v for k, v in asdict(config).items() if k not in ('steps', 'val_every', 'threads', 'workers', 'device')}
    return repr(sorted(keys.items()))


def _sample_inputs(data: dict, index: int, n_use: int, planes_d: np.ndarray) -> tuple[torch.Tensor, ...]:
    """rgb (1, 3, H, W), cost (1, D, H, W), seen (1, 1, H, W), depth (1, 1, H, W) of sample `index`
    with its first `n_use` neighbours."""
    gray_mhw = np.asarray(data['gray_nmhw'][index][:n_use], dtype=np.float32) / 255.0
    ref_rgb_hw3 = np.asarray(data['rgb_nhw3'][index])
    ref_gray_hw = (ref_rgb_hw3 @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0
    gain_m = ref_gray_hw.mean() / np.maximum(gray_mhw.mean(axis=(1, 2)), 1e-3)
    gray_mhw = np.clip(gray_mhw * gain_m[:, None, None], 0.0, 1.0)
    poses_m44 = np.asarray(data['poses_nm44'][index])
    volume = build_cost_volume(ref_gray_hw.astype(np.float32), poses_m44[0], gray_mhw, poses_m44[1:n_use + 1],
                               np.asarray(data['K_n33'][index]), planes_d)
    cost_1dhw, seen_11hw = network_inputs(volume, n_use)
    rgb_13hw = normalize_rgb(torch.from_numpy(np.array(ref_rgb_hw3))[None])
    depth_11hw = torch.from_numpy(np.array(data['depth_nhw'][index], dtype=np.float32))[None, None]
    return rgb_13hw, cost_1dhw, seen_11hw, depth_11hw


def _batch(data: dict, config: DepthTrainConfig, step: int, planes_d: np.ndarray) -> tuple[torch.Tensor, ...]:
    rng = np.random.default_rng([config.seed, step])
    parts = []
    for index in rng.integers(0, len(data['n_neighbours_n']), size=config.batch_size):
        n_have = int(data['n_neighbours_n'][index])
        rgb, cost, seen, depth = _sample_inputs(data, int(index), int(rng.integers(1, n_have + 1)), planes_d)
        rgb = rgb * float(rng.uniform(0.8, 1.25)) + float(rng.normal(0.0, 0.1))      # exposure / contrast jitter
        if rng.random() < 0.5:
            rgb, cost, seen, depth = (torch.flip(t, dims=(-1,)) for t in (rgb, cost, seen, depth))
        parts.append((rgb, cost, seen, depth))
    return tuple(torch.cat(tensors) for tensors in zip(*parts))


def depth_loss(inverse_depths: list[torch.Tensor], log_b_b1hw: torch.Tensor, depth_b1hw: torch.Tensor,
               arch: MVDepthNetConfig, nll_weight: float) -> torch.Tensor:
    """Multi-scale L1 of log depth + nll_weight * Laplace NLL of the full-resolution log error (see module doc)."""
    total = torch.zeros((), device=depth_b1hw.device)
    for scale, inverse_b1hw in enumerate(inverse_depths):
        target_b1hw = depth_b1hw if scale == 0 else F.interpolate(depth_b1hw, size=inverse_b1hw.shape[-2:],
                                                                  mode='nearest')
        valid = (target_b1hw > arch.z_min_m) & (target_b1hw < arch.z_max_m)
        error = (torch.log(inverse_b1hw.float()) + torch.log(target_b1hw.clamp(min=1e-3))).abs()
        level = error[valid].mean() if bool(valid.any()) else error.sum() * 0.0
        total = total + level / (2 ** scale)
        if scale == 0:
            log_b = log_b_b1hw.float().clamp(-8.0, 4.0)
            nll = error.detach() * torch.exp(-log_b) + log_b
            total = total + nll_weight * (nll[valid].mean() if bool(valid.any()) else nll.sum() * 0.0)
    return total


def validate(model: MVDepthNet, data: dict, n_samples: int, planes_d: np.ndarray,
             inference: NetworkDepthConfig = NetworkDepthConfig()) -> dict:
    """Rel / RMSE (0.5-5 m, all neighbours) of the dense prediction and of the pixels kept by the confidence."""
    model.eval()
    indices = np.linspace(0, len(data['n_neighbours_n']) - 1, min(n_samples, len(data['n_neighbours_n']))).astype(int)
    sums = {'dense': np.zeros(3), 'kept': np.zeros(3)}
    n_range = 0
    device = next(model.parameters()).device
    with torch.inference_mode():
        for index in indices:
            rgb, cost, seen, depth = _sample_inputs(data, int(index), int(data['n_neighbours_n'][index]), planes_d)
            inverse_depths, log_b = model(rgb.to(device), cost.to(device), seen.to(device))
            inverse_depths, log_b = [t.cpu() for t in inverse_depths], log_b.cpu()
            pred_hw = (1.0 / inverse_depths[0][0, 0].float()).numpy()
            gt_hw = depth[0, 0].numpy()
            in_range = (gt_hw >= EVAL_MIN_DEPTH_M) & (gt_hw <= EVAL_MAX_DEPTH_M)
            kept = in_range & (np.exp(log_b[0, 0].float().numpy()) <= inference.max_log_error)
            n_range += int(in_range.sum())
            for key, mask in (('dense', in_range), ('kept', kept)):
                difference = pred_hw[mask] - gt_hw[mask]
                sums[key] += (np.abs(difference / gt_hw[mask]).sum(), (difference ** 2).sum(), mask.sum())
    model.train()
    out = {}
    for key, (rel_sum, sq_sum, count) in sums.items():
        out[key] = {'rel': float(rel_sum / max(count, 1)), 'rmse_m': float(np.sqrt(sq_sum / max(count, 1))),
                    'kept_fraction': float(count / max(n_range, 1))}
    out['n_samples'] = int(len(indices))
    return out


def train(config: DepthTrainConfig, command: str, models_dir: Path | None, name: str = 'mvdepthnet',
          progress_factory=None) -> dict:
    """Train (or resume) and export the best model to `models_dir` (when given); returns the run summary."""
    torch.manual_seed(config.seed)
    torch.set_num_threads(int(config.threads))
    run_dir = Path(config.run_dir)
    sample_config = SampleConfig(n_frames=int(config.frames_per_room), working_width=int(config.working_width))
    progress = progress_factory(total=config.n_train_rooms + config.n_val_rooms, desc='render rooms') \
        if progress_factory else None
    train_data = read_cache(write_cache(run_dir / 'train_cache', list(range(TRAIN_SEED, TRAIN_SEED + config.n_train_rooms)),
                                        sample_config, config.workers, progress))
    val_data = read_cache(write_cache(run_dir / 'val_cache', list(range(VAL_SEED, VAL_SEED + config.n_val_rooms)),
                                      sample_config, config.workers, progress))
    if progress is not None:
        progress.close()
    arch = MVDepthNetConfig(base_channels=int(config.base_channels), working_width=int(config.working_width))
    planes_d = inverse_depth_planes(arch.z_min_m, arch.z_max_m, arch.n_planes)
    device = training_device(config.device)
    model = MVDepthNet(arch).to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=1e-4)
    checkpoint = RunCheckpoint(run_dir / 'checkpoint.pt', _config_key(config))
    step, history, best = 0, [], None
    resumed = checkpoint.resume(model, optimizer, device)
    if resumed is not None:
        step, history, best = resumed['step'], resumed['history'], resumed['best']
    use_bf16 = bool(config.bf16) and (device.type == 'cuda' or torch.backends.mkldnn.is_available())
    bar = progress_factory(total=config.steps, initial=step, desc='train depth') if progress_factory else None
    started = time.time()
    running = []
    model.train()
    while step < config.steps:
        set_learning_rate(optimizer, _learning_rate(config, step))
        rgb, cost, seen, depth = (t.to(device) for t in _batch(train_data, config, step, planes_d))
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16):
            inverse_depths, log_b = model(rgb, cost, seen)
        loss = depth_loss(inverse_depths, log_b, depth, arch, config.nll_weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        optimizer.step()
        running.append(loss.item())
        step += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f'{np.mean(running[-50:]):.4f}')
        if step % config.val_every == 0 or step == config.steps:
            scores = validate(model, val_data, config.val_samples, planes_d)
            history.append({'step': step, 'train_loss': float(np.mean(running[-config.val_every:])),
                            'lr': _learning_rate(config, step - 1), 'elapsed_s': round(time.time() - started, 1),
                            'validation': scores})
            if bar is not None:
                bar.write(f"step {step}: val dense Rel {scores['dense']['rel']:.3f}, kept Rel "
                          f"{scores['kept']['rel']:.3f} at {scores['kept']['kept_fraction']:.2f}")
            if best is None or scores['dense']['rel'] < best['validation']['dense']['rel']:
                best = {'step': step, 'validation': scores,
                        'model': {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}}
            checkpoint.save(model, optimizer, step=step, history=history, best=best, config=asdict(config))
    if bar is not None:
        bar.close()
    summary = {'best_step': best['step'], 'validation': best['validation'], 'history': history}
    if models_dir is not None:
        model.load_state_dict(best['model'])
        save_model(model.cpu(), name, Path(models_dir), arch.as_dict(), command=command, seed=config.seed,
                   data_version=DATA_VERSION, train_config=asdict(config),
                   seeds={'train': [TRAIN_SEED, TRAIN_SEED + config.n_train_rooms - 1],
                          'val': [VAL_SEED, VAL_SEED + config.n_val_rooms - 1]},
                   metrics={'validation': best['validation'], 'best_step': best['step']}, history=history)
    return summary
