"""What the three trainers (PSPNet, MVDepthNet, ClusterNet) share: the device, the learning-rate
schedule (a linear warm-up, then polynomial or cosine decay to 0) and a run's checkpoint, written
atomically and resumed only by a run of the same configuration.

A resumed run continues at the step it stopped at with the optimiser's state, so an interrupted
run takes the same steps as one that was not. The settings a resumed run may change (the number
of steps, how often it validates, threads) are left out of the configuration key by the trainer.
"""
from __future__ import annotations

import math
from pathlib import Path

import torch

from .errors import ConfigError
from .weights import load_checkpoint, save_checkpoint

SCHEDULES = ('poly', 'cosine')


def training_device(requested: str | None = 'auto') -> torch.device:
    """'auto' (or None): cuda when present, else cpu; else the device named."""
    if requested in (None, 'auto'):
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    return torch.device(requested)


def learning_rate(step: int, total_steps: int, base_lr: float, warmup_steps: int = 0,
                  schedule: str = 'cosine', power: float = 0.9) -> float:
    """The rate at `step` (0-based) of a run of total_steps: linear warm-up over warmup_steps, then
    'cosine' decay to 0 at total_steps, or 'poly' (1 - step / total) ** power with the warm-up
    applied as a factor (the PSPNet's schedule)."""
    if schedule not in SCHEDULES:
        raise ConfigError(f'unknown learning-rate schedule {schedule!r}: use one of {", ".join(SCHEDULES)}')
    if schedule == 'poly':
        warmup = min(1.0, (step + 1) / max(warmup_steps, 1))
        return base_lr * warmup * max(0.0, 1.0 - step / total_steps) ** power
    if step < warmup_steps:
        return base_lr * (step + 1) / warmup_steps
    progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
    return base_lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def set_learning_rate(optimizer: torch.optim.Optimizer, lr: float) -> None:
    for group in optimizer.param_groups:
        group['lr'] = lr


class RunCheckpoint:
    """The last state of a training run at `path`. key: what a run must share with the one that
    wrote the checkpoint to resume from it (a string; e.g. the repr of its configuration)."""

    def __init__(self, path: Path, key: str) -> None:
        self.path = Path(path)
        self.key = key

    def resume(self, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
               device: str | torch.device = 'cpu') -> dict | None:
        """Load model and optimizer from the checkpoint and return the rest of its state, or None
        when there is none yet.

        Raises:
            ConfigError: the checkpoint was written by a run of another configuration.
            ModelError: it is unreadable, or not a plain checkpoint.
        """
        if not self.path.is_file():
            return None
        state = load_checkpoint(self.path, device)
        if state.get('key') != self.key:
            raise ConfigError(f'{self.path} was written by a different training configuration: resume with the '
                              'same options, use another --run-dir, or delete it to start over')
        model.load_state_dict(state.pop('model'))
        optimizer.load_state_dict(state.pop('optimizer'))
        return state

    def save(self, model: torch.nn.Module, optimizer: torch.optim.Optimizer, **state) -> None:
        """Write the model, the optimizer and `state` (plain numbers, strings, lists, dicts, tensors) atomically."""
        save_checkpoint({'model': model.state_dict(), 'optimizer': optimizer.state_dict(), 'key': self.key, **state},
                        self.path)
