"""Loading the shipped ClusterNet weights: models/clusternet.pt checked against its manifest.

The manifest (models/clusternet.manifest.json) records the sha256 of the weights file, the
architecture (n_clusters), the exact training command and seed, the data version and the
validation metrics. Nothing is ever downloaded: a missing or corrupt file is a ModelError that
says how to restore or retrain it. The folder is the repository's models/ unless the environment
variable PERIMETER_MODELS_DIR names another one.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from ..errors import ModelError
from .clusternet import ClusterNet

MODEL_FILE = 'clusternet.pt'
MANIFEST_FILE = 'clusternet.manifest.json'
_REPO_MODELS_DIR = Path(__file__).resolve().parents[5] / 'models'
_RETRAIN_HINT = ('restore it with `git checkout -- models/` or retrain with `perimeter train-clusternet` '
                 '(the manifest records the exact command)')


@dataclass(frozen=True)
class ModelFiles:
    """Paths of a weights file and its manifest."""

    weights: Path
    manifest: Path


def model_files(folder: str | Path | None = None) -> ModelFiles:
    """clusternet.pt and its manifest in `folder` (default: $PERIMETER_MODELS_DIR, else the repository's models/)."""
    folder = Path(os.environ.get('PERIMETER_MODELS_DIR', _REPO_MODELS_DIR) if folder is None else folder)
    return ModelFiles(folder / MODEL_FILE, folder / MANIFEST_FILE)


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, 'rb') as stream:
        for block in iter(lambda: stream.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(path: Path) -> dict:
    """The manifest's JSON object; ModelError when it is missing or unreadable."""
    if not path.is_file():
        raise ModelError(f'ClusterNet manifest {path} is missing: {_RETRAIN_HINT}')
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ModelError(f'ClusterNet manifest {path} is unreadable ({err}): {_RETRAIN_HINT}') from err
    missing = {'sha256', 'n_clusters'} - set(manifest)
    if missing:
        raise ModelError(f'ClusterNet manifest {path} lacks {sorted(missing)}: {_RETRAIN_HINT}')
    return manifest


def load_clusternet(files: ModelFiles | None = None, device: str = 'cpu') -> ClusterNet:
    """The shipped ClusterNet in eval mode on `device`, after checking the weights' sha256.

    Raises ModelError when a file is missing, the hash differs from the manifest's, or the
    weights do not fit the architecture the manifest names.
    """
    files = model_files() if files is None else files
    manifest = read_manifest(files.manifest)
    if not files.weights.is_file():
        raise ModelError(f'ClusterNet weights {files.weights} are missing: {_RETRAIN_HINT}')
    stat = files.weights.stat()
    return _load_checked(str(files.weights), str(files.manifest), stat.st_size, stat.st_mtime_ns,
                         manifest['sha256'], int(manifest['n_clusters']), device)


@functools.lru_cache(maxsize=4)
def _load_checked(weights: str, manifest: str, size_bytes: int, mtime_ns: int, sha256: str, n_clusters: int,
                  device: str) -> ClusterNet:
    """Cached per file identity (path, size, mtime) so that each estimate does not re-read the model."""
    actual = sha256_of(Path(weights))
    if actual != sha256:
        raise ModelError(f'ClusterNet weights {weights} are corrupt or were replaced: sha256 {actual} differs from '
                         f'{sha256} in {manifest}; {_RETRAIN_HINT}')
    try:
        state = torch.load(weights, map_location=device, weights_only=True)
        model = ClusterNet(n_clusters=n_clusters)
        model.load_state_dict(state)
    except (RuntimeError, ValueError, KeyError, EOFError) as err:
        raise ModelError(f'ClusterNet weights {weights} do not fit the architecture in {manifest} ({err}); '
                         f'{_RETRAIN_HINT}') from err
    return model.to(device).eval()
