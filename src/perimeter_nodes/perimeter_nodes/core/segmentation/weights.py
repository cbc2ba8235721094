"""Shipped segmentation weights: `models/<name>.pt` (a bare state dict) plus `models/<name>.manifest.json`.

The manifest records the architecture (`PSPNetConfig` fields), the sha256 of the weights file, the
command and seed that trained it and its metrics. Loading checks the hash before unpickling anything
(`torch.load(weights_only=True)`), builds the network from the manifest and returns it in eval mode.
"""
from __future__ import annotations

import hashlib
import json
import os
from datetime import datetime, timezone
from pathlib import Path

import torch

from ..errors import ModelError
from .pspnet import PSPNet, PSPNetConfig

MODELS_DIR_ENV = 'PERIMETER_MODELS_DIR'


def default_models_dir() -> Path:
    """$PERIMETER_MODELS_DIR, else the repository's models/ folder (editable install)."""
    if os.environ.get(MODELS_DIR_ENV):
        return Path(os.environ[MODELS_DIR_ENV])
    return Path(__file__).resolve().parents[5] / 'models'


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open('rb') as stream:
        for block in iter(lambda: stream.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(name: str, models_dir: Path | None = None) -> dict:
    """The manifest `<models_dir>/<name>.manifest.json` as a dict. Raises ModelError when missing or unreadable."""
    models_dir = default_models_dir() if models_dir is None else Path(models_dir)
    path = models_dir / f'{name}.manifest.json'
    if not path.is_file():
        raise ModelError(f'segmentation model manifest {path} not found: train one with `perimeter train-seg '
                         f'--model {name}`, or point ${MODELS_DIR_ENV} at the folder holding {name}.pt and {name}.manifest.json')
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ModelError(f'segmentation model manifest {path} is unreadable ({err}): restore it from git') from err
    for key in ('file', 'sha256', 'architecture'):
        if key not in manifest:
            raise ModelError(f"manifest {path} lacks '{key}': rewrite it with `perimeter train-seg`")
    return manifest


def load_segmentation_model(name: str = 'pspnet_r18', models_dir: Path | None = None,
                            device: str | torch.device = 'cpu') -> PSPNet:
    """The trained PSPNet `name` from `models_dir` (default `default_models_dir()`), in eval mode.

    Raises:
        ModelError: manifest or weights missing, hash mismatch (corrupt or replaced file), or weights
            that do not fit the architecture the manifest describes.
    """
    models_dir = default_models_dir() if models_dir is None else Path(models_dir)
    manifest = read_manifest(name, models_dir)
    weights_path = models_dir / manifest['file']
    if not weights_path.is_file():
        raise ModelError(f'segmentation weights {weights_path} not found (named by {name}.manifest.json): '
                         'fetch them with `git lfs pull`/`git checkout`, or retrain with `perimeter train-seg`')
    actual = sha256_of(weights_path)
    if actual != manifest['sha256']:
        raise ModelError(f'segmentation weights {weights_path} are corrupt: sha256 {actual[:12]}... does not match '
                         f"the manifest's {str(manifest['sha256'])[:12]}...; restore the file or retrain")
    try:
        config = PSPNetConfig.from_dict(manifest['architecture'])
        model = PSPNet(config)
        state = torch.load(weights_path, map_location='cpu', weights_only=True)
        model.load_state_dict(state)
    except Exception as err:  # torch raises RuntimeError/KeyError/pickle errors; ConfigError on a bad config
        raise ModelError(f'cannot load segmentation weights {weights_path} into the architecture of {name}.manifest.json '
                         f'({err}); the files do not belong together: retrain with `perimeter train-seg`') from err
    return model.to(device).eval()


def save_segmentation_model(model: PSPNet, name: str, models_dir: Path, *, command: str, seed: int,
                            metrics: dict, training: dict) -> Path:
    """Write `<models_dir>/<name>.pt` (state dict only, no optimizer state) and its manifest; returns the .pt path."""
    models_dir = Path(models_dir)
    models_dir.mkdir(parents=True, exist_ok=True)
    weights_path = models_dir / f'{name}.pt'
    state = {k: v.detach().to('cpu').contiguous() for k, v in model.state_dict().items()}
    torch.save(state, weights_path)
    manifest = {'name': name, 'file': weights_path.name, 'sha256': sha256_of(weights_path),
                'size_bytes': weights_path.stat().st_size, 'architecture': model.config.as_dict(),
                'command': command, 'seed': seed, 'metrics': metrics, 'training': training,
                'torch': torch.__version__, 'created_utc': datetime.now(timezone.utc).isoformat(timespec='seconds')}
    (models_dir / f'{name}.manifest.json').write_text(json.dumps(manifest, indent=1) + '\n')
    return weights_path
