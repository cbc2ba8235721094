"""Training the wall segmentation PSPNet (from scratch, or on from shipped weights): synthetic frames
plus real pseudo-labels.

Each batch mixes augmented crops of the cached synthetic frames with a share of real frames whose
labels come from the geometric labeller on the sensor depth (train split of each capture).
Cross-entropy (IGNORE_LABEL pixels excluded) weighted up near class boundaries, and for a network
with a layout head the binary cross-entropy of the empty room's floor on the synthetic frames
(`layout_loss`); optionally the classes held to the starting network's by distillation
(`distillation_loss`); AdamW with linear warm-up and polynomial decay.
A checkpoint (model + optimizer + iteration) is written to the run folder every few hundred
iterations and training resumes from it (also with a changed iteration count); the best model on
the validation frames (synthetic validation rooms and the real validation split) is exported
without optimizer state.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import ConfigError, ModelError
from ..training import RunCheckpoint, learning_rate, set_learning_rate, training_device
from ..types import LABEL_FLOOR, LABEL_WALL
from ..weights import load_checkpoint, save_checkpoint, sha256_of
from .data import (IGNORE_LABEL, AugmentConfig, augment, cached_pseudo_labels, read_synthetic_cache,
                   write_synthetic_cache)
from .evaluation import WallScorer, WallScores
from .network import NetworkSegmenter
from .pspnet import PRESETS, PSPNet, normalize_rgb
from .weights import load_segmentation_model, save_segmentation_model

# Seeds of the synthetic rooms: training, validation (model selection) and test (benchmark only).
SYNTHETIC_TRAIN_SEED, SYNTHETIC_VAL_SEED, SYNTHETIC_TEST_SEED = 1000, 1001, 2000


@dataclass(frozen=True)
class TrainConfig:
    """model: a PRESETS name; run_dir: checkpoints and caches; size_wh: rendered/cached frame size;
    synthetic_rooms x frames_per_room: the synthetic training set; val_rooms x frames_per_room / 2:
    the synthetic validation set; real_captures: (format, folder) RGB-D captures for pseudo-labels;
    real_fraction: share of each batch taken from them; iterations, batch_size, learning_rate,
    weight_decay, warmup_iterations: the optimisation; eval_every / checkpoint_every: in iterations;
    threads: torch CPU threads; seed: batch sampling and initialisation; init_from: a weights file
    with its manifest beside it (e.g. models/pspnet_r18.pt) that starts the run instead of a random
    initialisation (continued training; same architecture as `model`, or the same without the
    decoder); boundary_weight / boundary_radius_px / class_weights (other, floor, wall, ceiling):
    `boundary_weighted_loss`; freeze_backbone: train the pyramid and the head only, the backbone's
    weights and batch-norm statistics kept as init_from has them; layout_weight: the layout loss
    (`layout_loss`, synthetic frames only) beside the classes' of a network with a layout head;
    layout_only: train its layout head alone, all else (batch-norm statistics too) kept as
    init_from has it, so that the classes come out exactly as they went in (the export is the
    evaluation of best synthetic validation layout IoU, `score_network`); distill_weight d in
    [0, 1]: the classes' loss is (1 - d) x the labels' + d x `distillation_loss` towards init_from's
    classes on the same crops, to hold the classes near those it started with while the layout
    moves the shared features (1: the classes learn from init_from alone; measured in
    docs/benchmarks.md, it slows their drift on real frames but does not stop it); freeze_batchnorm:
    every batch-norm layer keeps init_from's statistics (normalises with them in training too),
    so the mix of the training batches does not move what the network does on real frames."""

    model: str = 'pspnet_r18'
    run_dir: Path = Path('runs/seg')
    size_wh: tuple[int, int] = (320, 256)
    synthetic_rooms: int = 150
    frames_per_room: int = 20
    val_rooms: int = 6
    real_captures: tuple[tuple[str, str], ...] = ()
    real_fraction: float = 0.25
    iterations: int = 4000
    batch_size: int = 8
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    warmup_iterations: int = 100
    eval_every: int = 500
    checkpoint_every: int = 100
    threads: int = 1
    seed: int = 0
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    init_from: Path | None = None
    boundary_weight: float = 3.0
    boundary_radius_px: int = 2
    class_weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    freeze_backbone: bool = False
    layout_weight: float = 1.0
    layout_only: bool = False
    distill_weight: float = 0.0
    freeze_batchnorm: bool = False

    def __post_init__(self) -> None:
        if self.model not in PRESETS:
            raise ConfigError(f'model {self.model!r} is unknown: use one of {sorted(PRESETS)}')
        if self.iterations < 1 or self.batch_size < 1 or not 0.0 <= self.real_fraction < 1.0:
            raise ConfigError('need iterations >= 1, batch_size >= 1 and 0 <= real_fraction < 1')
        if len(self.class_weights) != 4 or min(self.class_weights) <= 0 or self.boundary_weight <= 0 \
                or self.layout_weight <= 0:
            raise ConfigError(f'need four class weights > 0 (other, floor, wall, ceiling), boundary_weight > 0 and '
                              f'layout_weight > 0, got {self.class_weights}, {self.boundary_weight} and '
                              f'{self.layout_weight}')
        if not 0.0 <= self.distill_weight <= 1.0:
            raise ConfigError(f'distill_weight must lie in [0, 1], got {self.distill_weight}')
        if (self.freeze_backbone or self.freeze_batchnorm or self.layout_only or self.distill_weight > 0) \
                and self.init_from is None:
            raise ConfigError('freeze_backbone, freeze_batchnorm, layout_only and distill_weight keep to the '
                              'weights of init_from: give init_from (--init-from)')
        if self.layout_only and self.distill_weight > 0:
            raise ConfigError('layout_only keeps the classes exactly: distill_weight has nothing to do, leave it 0')
        if self.layout_only and not PRESETS[self.model].layout_head:
            raise ConfigError(f'layout_only trains the layout head, which {self.model} lacks')
        if self.real_fraction > 0 and not self.real_captures:
            raise ConfigError('real_fraction > 0 needs real_captures (or set real_fraction 0)')


@dataclass(frozen=True)
class TrainResult:
    """best_iteration and its validation scores; weights_path: the exported model; seconds: wall time."""

    best_iteration: int
    val_scores: dict
    weights_path: Path | None
    seconds: float


class _Pools:
    """Training and validation arrays: synthetic cache (memory-mapped) and real pseudo-labels."""

    def __init__(self, config: TrainConfig, progress_factory):
        w, h = config.size_wh
        run_dir = Path(config.run_dir)
        n = config.synthetic_rooms * config.frames_per_room
        train_dir = run_dir / f'synthetic_s{SYNTHETIC_TRAIN_SEED}_{w}x{h}'
        with progress_factory(total=n, desc='render synthetic train frames', unit='frame') as bar:
            write_synthetic_cache(train_dir, SYNTHETIC_TRAIN_SEED, config.synthetic_rooms, config.frames_per_room,
                                  w, h, bar)
        self.synthetic_rgb_nhw3, self.synthetic_labels_nhw, self.synthetic_layout_nhw = read_synthetic_cache(train_dir)
        val_dir = run_dir / f'synthetic_s{SYNTHETIC_VAL_SEED}_{w}x{h}'
        with progress_factory(total=config.val_rooms * max(1, config.frames_per_room // 2),
                              desc='render synthetic val frames', unit='frame') as bar:
            write_synthetic_cache(val_dir, SYNTHETIC_VAL_SEED, config.val_rooms, max(1, config.frames_per_room // 2),
                                  w, h, bar)
        val_rgb_nhw3, val_labels_nhw, self.val_layout_nhw = read_synthetic_cache(val_dir)
        self.val = {'synthetic': (val_rgb_nhw3, val_labels_nhw)}
        real_rgb, real_labels, real_layout = [], [], []
        for fmt, folder in config.real_captures:
            arrays = cached_pseudo_labels(run_dir / f'pseudo_{Path(folder).name}_{w}x{h}.npz', fmt, Path(folder), w, h)
            real_rgb.append(arrays['train_rgb_nhw3'])
            real_labels.append(arrays['train_labels_nhw'])
            real_layout.append(arrays['train_layout_nhw'])
            self.val[f'real_{Path(folder).name}'] = (arrays['val_rgb_nhw3'], arrays['val_labels_nhw'])
        self.real_rgb_nhw3 = np.concatenate(real_rgb) if real_rgb else None
        self.real_labels_nhw = np.concatenate(real_labels) if real_labels else None
        self.real_layout_nhw = np.concatenate(real_layout) if real_layout else None

    def batch(self, config: TrainConfig, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, H, W, 3) uint8 RGB, (B, H, W) int64 labels and (B, H, W) int64 floor layout (1 the
        empty room's floor, 0 not, IGNORE_LABEL unknown) of augmented crops."""
        n_real = int(round(config.batch_size * config.real_fraction)) if self.real_rgb_nhw3 is not None else 0
        rgb, maps = [], []
        for k in range(config.batch_size):
            if k < n_real:
                i = int(rng.integers(len(self.real_rgb_nhw3)))
                rgb_hw3, labels_hw, layout_hw = self.real_rgb_nhw3[i], self.real_labels_nhw[i], self.real_layout_nhw[i]
            else:
                i = int(rng.integers(len(self.synthetic_rgb_nhw3)))
                rgb_hw3, labels_hw = np.asarray(self.synthetic_rgb_nhw3[i]), np.asarray(self.synthetic_labels_nhw[i])
                layout_hw = np.asarray(self.synthetic_layout_nhw[i])
            rgb_hw3, maps_hw2 = augment(rgb_hw3, np.stack([labels_hw, layout_hw], axis=-1), rng, config.augment)
            rgb.append(rgb_hw3)
            maps.append(maps_hw2)
        maps_bhw2 = torch.from_numpy(np.stack(maps).astype(np.int64))
        return torch.from_numpy(np.stack(rgb)), maps_bhw2[..., 0], maps_bhw2[..., 1]


def boundary_weighted_loss(logits_bkhw: torch.Tensor, labels_bhw: torch.Tensor, weight: float,
                           radius_px: int, class_weights: tuple[float, ...] | None = None) -> torch.Tensor:
    """Cross-entropy (IGNORE_LABEL pixels excluded) with the pixels within radius_px of a boundary
    between two classes weighted `weight` times the others: the wall/floor contact that the floor
    scan reads is such a boundary, and in plain cross-entropy it is a small share of the pixels.
    class_weights (one per class) weigh each pixel by its true class besides: furniture taken for
    floor puts a wall far beyond the real one, a costlier mistake than the other way round."""
    per_pixel_bhw = F.cross_entropy(logits_bkhw, labels_bhw, ignore_index=IGNORE_LABEL, reduction='none')
    class_bhw = (labels_bhw != IGNORE_LABEL).float()
    if class_weights is not None:
        weights_k = torch.tensor(class_weights, dtype=per_pixel_bhw.dtype, device=labels_bhw.device)
        class_bhw = class_bhw * weights_k[labels_bhw.clamp(0, len(class_weights) - 1)]
    weight_bhw = class_bhw
    if weight != 1.0 and radius_px > 0:
        classes_k = torch.arange(logits_bkhw.shape[1], device=labels_bhw.device)
        one_hot_bkhw = (labels_bhw[:, None] == classes_k[None, :, None, None]).float()
        present_bkhw = F.max_pool2d(one_hot_bkhw, 2 * radius_px + 1, stride=1, padding=radius_px)
        near_boundary_bhw = (present_bkhw.sum(dim=1) > 1).float()
        weight_bhw = class_bhw * (1.0 + (weight - 1.0) * near_boundary_bhw)
    return (per_pixel_bhw * weight_bhw).sum() / weight_bhw.sum().clamp(min=1.0)


def layout_loss(logits_bhw: torch.Tensor, layout_bhw: torch.Tensor, weight: float, radius_px: int) -> torch.Tensor:
    """Binary cross-entropy of the layout logit against the empty room's floor (1 / 0; IGNORE_LABEL
    pixels excluded), the pixels within radius_px of its edge, the walls' foot that the floor scan
    reads, weighted `weight` times the others."""
    known_bhw = (layout_bhw != IGNORE_LABEL).float()
    target_bhw = (layout_bhw == 1).float()
    per_pixel_bhw = F.binary_cross_entropy_with_logits(logits_bhw, target_bhw, reduction='none')
    weight_bhw = known_bhw
    if weight != 1.0 and radius_px > 0:
        size = 2 * radius_px + 1
        high_bhw = F.max_pool2d((target_bhw * known_bhw)[:, None], size, stride=1, padding=radius_px)[:, 0]
        low_bhw = -F.max_pool2d(-(target_bhw + (1 - known_bhw))[:, None], size, stride=1, padding=radius_px)[:, 0]
        weight_bhw = known_bhw * (1.0 + (weight - 1.0) * (high_bhw != low_bhw).float())
    return (per_pixel_bhw * weight_bhw).sum() / weight_bhw.sum().clamp(min=1.0)


def distillation_loss(logits_bkhw: torch.Tensor, teacher_logits_bkhw: torch.Tensor) -> torch.Tensor:
    """Mean over pixels of KL(teacher || network) between the class distributions (temperature 1):
    zero where the network's classes equal the teacher's."""
    teacher_bkhw = F.softmax(teacher_logits_bkhw, dim=1)
    kl_bkhw = teacher_bkhw * (F.log_softmax(teacher_logits_bkhw, dim=1) - F.log_softmax(logits_bkhw, dim=1))
    return kl_bkhw.sum(dim=1).mean()


def score_network(model: PSPNet, rgb_nhw3: np.ndarray, labels_nhw: np.ndarray,
                  layout_nhw: np.ndarray | None = None) -> tuple[WallScores, float | None]:
    """Wall scores of the network alone (no geometry) on frames with reference labels (IGNORE_LABEL
    unscored) and, given their reference layouts (1 floor, 0 not, IGNORE_LABEL unscored), the IoU
    of the network's empty-room floor from pixel counts over all frames (None without), in one pass."""
    segmenter = NetworkSegmenter(model)
    scorer = WallScorer()
    inter = union = 0
    for i, (rgb_hw3, labels_hw) in enumerate(zip(rgb_nhw3, labels_nhw)):
        segmentation = segmenter.segment_full(np.asarray(rgb_hw3))
        labels_hw = np.asarray(labels_hw)
        scorer.add(segmentation.labels_hw, labels_hw, labels_hw != IGNORE_LABEL)
        if layout_nhw is not None:
            predicted_hw, layout_hw = segmentation.layout_floor_hw, np.asarray(layout_nhw[i])
            known_hw, true_hw = layout_hw != IGNORE_LABEL, layout_hw == 1
            inter += int(np.sum(predicted_hw & true_hw & known_hw))
            union += int(np.sum((predicted_hw | true_hw) & known_hw))
    return scorer.scores(), None if layout_nhw is None else inter / max(union, 1)


def _train_mode(model: PSPNet, config: TrainConfig) -> None:
    """Training mode, the frozen parts (their batch-norm statistics too) excepted."""
    if config.layout_only:
        model.eval()
        model.layout.train()
        return
    model.train()
    if config.freeze_backbone:
        model.backbone.eval()
    if config.freeze_batchnorm:
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.eval()


def _validate(model: PSPNet, pools: _Pools, config: TrainConfig) -> dict:
    model.eval()
    scores = {}
    for name, (rgb_nhw3, labels_nhw) in pools.val.items():
        layout_nhw = pools.val_layout_nhw if name == 'synthetic' and model.config.layout_head else None
        wall_scores, layout_iou = score_network(model, rgb_nhw3, labels_nhw, layout_nhw)
        scores[name] = wall_scores.as_dict() | ({} if layout_iou is None else {'layout_iou': layout_iou})
    _train_mode(model, config)
    return scores


def _selection_score(val_scores: dict, config: TrainConfig) -> float:
    """Mean wall IoU of the synthetic and the real validation sets (real captures averaged first);
    for `layout_only`, whose classes do not move, the synthetic layout IoU."""
    if config.layout_only:
        return val_scores['synthetic']['layout_iou']
    real = [s['wall_iou'] for name, s in val_scores.items() if name.startswith('real_')]
    synthetic = val_scores['synthetic']['wall_iou']
    return synthetic if not real else 0.5 * (synthetic + float(np.mean(real)))


def _learning_rate(config: TrainConfig, iteration: int) -> float:
    return learning_rate(iteration, config.iterations, config.learning_rate, config.warmup_iterations, 'poly')


def train(config: TrainConfig, progress_factory, command: str, models_dir: Path | None) -> TrainResult:
    """Run (or resume) training; export the best model to `models_dir` (skipped when None).

    progress_factory: a tqdm-like constructor (total=, desc=, unit=, initial=) used as a context manager.
    """
    start = time.monotonic()
    torch.set_num_threads(config.threads)
    device = training_device()
    run_dir = Path(config.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    pools = _Pools(config, progress_factory)

    torch.manual_seed(config.seed)
    model = PSPNet(PRESETS[config.model]).to(device)
    if config.freeze_backbone:
        model.backbone.requires_grad_(False)
    if config.layout_only:
        model.requires_grad_(False)
        model.layout.requires_grad_(True)
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=config.learning_rate,
                                  weight_decay=config.weight_decay)
    best_path = run_dir / f'{config.model}_best.pt'
    last = RunCheckpoint(run_dir / f'{config.model}_last.pt', _config_key(config))
    iteration, best = 0, {'iteration': -1, 'score': -1.0, 'val': {}}
    resumed = last.resume(model, optimizer, device)
    if resumed is not None:
        iteration, best = resumed['iteration'], resumed['best']
    elif config.init_from is not None:
        _load_initial_weights(model, Path(config.init_from))
    teacher = None
    if config.distill_weight > 0:
        teacher = load_segmentation_model(Path(config.init_from).stem, Path(config.init_from).parent).to(device)
        teacher.eval().requires_grad_(False)
    _train_mode(model, config)
    with progress_factory(total=config.iterations, initial=iteration, desc=f'train {config.model}',
                          unit='it') as bar:
        while iteration < config.iterations:
            rng = np.random.default_rng([config.seed, iteration])
            rgb_bhw3, labels_bhw, layout_bhw = pools.batch(config, rng)
            set_learning_rate(optimizer, _learning_rate(config, iteration))
            input_bchw = normalize_rgb(rgb_bhw3.to(device))
            logits_bkhw = model(input_bchw)
            k = model.config.num_classes
            loss = torch.zeros((), device=device)
            if not config.layout_only and config.distill_weight < 1:
                loss = (1 - config.distill_weight) * boundary_weighted_loss(
                    logits_bkhw[:, :k], labels_bhw.to(device), config.boundary_weight, config.boundary_radius_px,
                    config.class_weights)
            if teacher is not None:
                with torch.no_grad():
                    teacher_bkhw = teacher(input_bchw)[:, :k]
                loss = loss + config.distill_weight * distillation_loss(logits_bkhw[:, :k], teacher_bkhw)
            if model.config.layout_head:
                loss = loss + config.layout_weight * layout_loss(logits_bkhw[:, k], layout_bhw.to(device),
                                                                 config.boundary_weight, config.boundary_radius_px)
            if not torch.isfinite(loss):
                raise ModelError(f'training diverged at iteration {iteration} (loss {loss.item()}): '
                                 'lower --lr and delete the run folder to start over')
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            iteration += 1
            bar.update(1)
            bar.set_postfix(loss=f'{loss.item():.3f}', lr=f'{optimizer.param_groups[0]["lr"]:.1e}',
                            best=f'{best["score"]:.3f}')
            if iteration % config.eval_every == 0 or iteration == config.iterations:
                val = _validate(model, pools, config)
                score = _selection_score(val, config)
                layout = f', synthetic layout IoU {val["synthetic"]["layout_iou"]:.3f}' \
                    if 'layout_iou' in val['synthetic'] else ''
                bar.write(f'iteration {iteration}: ' + ', '.join(f'{k} wall IoU {v["wall_iou"]:.3f}'
                                                                  for k, v in val.items()) + layout)
                if score > best['score']:
                    best = {'iteration': iteration, 'score': score, 'val': val}
                    save_checkpoint({'model': model.state_dict(), 'best': best}, best_path)
            if iteration % config.checkpoint_every == 0 or iteration == config.iterations:
                last.save(model, optimizer, iteration=iteration, best=best)

    weights_path = None
    if models_dir is not None:
        export = PSPNet(PRESETS[config.model])
        export.load_state_dict(load_checkpoint(best_path)['model'])
        training = {key: (str(value) if isinstance(value, Path) else value)
                    for key, value in asdict(config).items() if key != 'augment'}
        training.update(augment=asdict(config.augment), best_iteration=best['iteration'],
                        device=str(device), synthetic_seeds={'train': SYNTHETIC_TRAIN_SEED, 'val': SYNTHETIC_VAL_SEED,
                                                             'test': SYNTHETIC_TEST_SEED},
                        real_split='per capture, frame order: even frames of the first half train, odd frames of '
                                   'the first half validate, the second half is held out')
        if config.init_from is not None:
            training['init_from'] = {'file': str(config.init_from), 'sha256': sha256_of(Path(config.init_from))}
        weights_path = save_segmentation_model(export.eval(), config.model, Path(models_dir), command=command,
                                               seed=config.seed, metrics={'validation': best['val']}, training=training)
    return TrainResult(best['iteration'], best['val'], weights_path, time.monotonic() - start)


def _load_initial_weights(model: PSPNet, weights_path: Path) -> None:
    """Copy the weights of `weights_path` (hash checked against the manifest beside it) into `model`.
    A network without the stride-4 decoder starts one with it: backbone, pyramid and head are
    copied, the decoder starts fresh (the old classifier is not used). A network without the
    layout head starts one with it: all is copied, and the layout head starts as the class head's
    floor-against-wall log-odds (`_start_layout_from_classes`)."""
    start = load_segmentation_model(weights_path.stem, weights_path.parent)
    gains_decoder = not start.config.decoder_channels and model.config.decoder_channels \
        and replace(start.config, decoder_channels=model.config.decoder_channels,
                    layout_head=model.config.layout_head) == model.config
    gains_layout = not start.config.layout_head and replace(start.config, layout_head=True) == model.config
    if start.config != model.config and not (gains_decoder or gains_layout):
        raise ConfigError(f'{weights_path} holds a {start.config} network, not the {model.config} being trained: '
                          'pass the --model it was trained as')
    if gains_layout:
        missing = model.load_state_dict(start.state_dict(), strict=False).missing_keys
        if any(not name.startswith('layout.') for name in missing):
            raise ConfigError(f'{weights_path} lacks {[n for n in missing if not n.startswith("layout.")]}: '
                              'it cannot start this network')
        _start_layout_from_classes(model)
        return
    if not gains_decoder:
        model.load_state_dict(start.state_dict())
        return
    shapes = {name: tensor.shape for name, tensor in model.state_dict().items()}
    state = {name: tensor for name, tensor in start.state_dict().items() if shapes.get(name) == tensor.shape}
    missing = model.load_state_dict(state, strict=False).missing_keys
    if any(not name.startswith(('decoder.', 'layout.')) for name in missing):
        raise ConfigError(f'{weights_path} lacks {[n for n in missing if not n.startswith(("decoder.", "layout."))]}: '
                          'it cannot start this network')


def _start_layout_from_classes(model: PSPNet) -> None:
    """Start the layout head as a copy of the class head whose output is the floor's logit less the
    wall's: the layout then begins as "floor rather than wall", true of the empty room's floor
    wherever the classes see floor, and has only to learn where furniture hides it (a head started
    at random has to learn the floor itself, and from frozen features learns it poorly). A network
    with the decoder, whose class head has no classifier of its own, keeps the fresh head."""
    if model.decoder is not None:
        return
    with torch.no_grad():
        model.layout[0].load_state_dict(model.head[0].state_dict())
        classifier, layout = model.head[2], model.layout[2]
        floor, wall = slice(LABEL_FLOOR, LABEL_FLOOR + 1), slice(LABEL_WALL, LABEL_WALL + 1)
        layout.weight.copy_(classifier.weight[floor] - classifier.weight[wall])
        layout.bias.copy_(classifier.bias[floor] - classifier.bias[wall])


def _config_key(config: TrainConfig) -> str:
    """The settings a resumed run must share with the run that wrote the checkpoint. `iterations` may
    change: the learning-rate schedule is recomputed for the new total (to shorten or extend a run)."""
    keys = asdict(config)
    keys.pop('iterations')
    keys.pop('eval_every')
    keys.pop('checkpoint_every')
    keys.pop('threads')
    return repr(sorted((k, str(v)) for k, v in keys.items()))

