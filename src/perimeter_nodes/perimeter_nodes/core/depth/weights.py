"""The shipped depth network: models/<name>.pt checked against models/<name>.manifest.json (see core.weights)."""
from __future__ import annotations

from pathlib import Path

import torch

from ..errors import ModelError
from ..weights import load_state
from . import DEFAULT_DEPTH_MODEL
from .network import MVDepthNet, MVDepthNetConfig
_RETRAIN = 'perimeter train-depth'


def load_depth_model(name: str = DEFAULT_DEPTH_MODEL, models_dir: Path | None = None,
                     device: str | torch.device = 'cpu') -> MVDepthNet:
    """The trained MVDepthNet `name` from `models_dir` (default: core.weights.default_models_dir()), in eval mode.

    Raises:
        ModelError: files missing or corrupt, or weights that do not fit the manifest's architecture.
    """
    manifest, state = load_state(name, models_dir, _RETRAIN)
    try:
        model = MVDepthNet(MVDepthNetConfig.from_dict(manifest['architecture']))
        model.load_state_dict(state)
    except Exception as err:  # ConfigError on a bad architecture, RuntimeError on mismatched tensors
        raise ModelError(f'cannot load depth weights {name}.pt into the architecture of {name}.manifest.json ({err}): '
                         f'the files do not belong together; retrain with `{_RETRAIN}`') from err
    return model.to(device).eval()
