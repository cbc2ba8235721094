"""Shipped segmentation weights: `models/<name>.pt` (a bare state dict) plus `models/<name>.manifest.json`
(see core.weights). The manifest's architecture holds the `PSPNetConfig` fields."""
from __future__ import annotations

from pathlib import Path

import torch

from ..errors import ModelError
from ..weights import MODELS_DIR_ENV, default_models_dir, load_state, save_model
from .pspnet import PSPNet, PSPNetConfig

__all__ = ['MODELS_DIR_ENV', 'default_models_dir', 'load_segmentation_model', 'save_segmentation_model']
_RETRAIN = 'perimeter train-seg'


def load_segmentation_model(name: str = 'pspnet_r18', models_dir: Path | None = None,
                            device: str | torch.device = 'cpu') -> PSPNet:
    """The trained PSPNet `name` from `models_dir` (default `default_models_dir()`), in eval mode.

    Raises:
        ModelError: manifest or weights missing, hash mismatch (corrupt or replaced file), or weights
            that do not fit the architecture the manifest describes.
    """
    manifest, state = load_state(name, models_dir, f'{_RETRAIN} --model {name}')
    try:
        model = PSPNet(PSPNetConfig.from_dict(manifest['architecture']))
        model.load_state_dict(state)
    except Exception as err:  # ConfigError on a bad config, RuntimeError/KeyError on mismatched tensors
        raise ModelError(f'cannot load segmentation weights {name}.pt into the architecture of {name}.manifest.json '
                         f'({err}); the files do not belong together: retrain with `{_RETRAIN}`') from err
    return model.to(device).eval()


def save_segmentation_model(model: PSPNet, name: str, models_dir: Path, *, command: str, seed: int,
                            metrics: dict, training: dict) -> Path:
    """Write `<models_dir>/<name>.pt` (state dict only, no optimizer state) and its manifest; returns the .pt path."""
    return save_model(model, name, models_dir, model.config.as_dict(), command=command, seed=seed, metrics=metrics,
                      training=training)
