"""Shipped network weights: `models/<name>.pt` (a bare state dict) next to `models/<name>.manifest.json`.

The manifest records the architecture, the sha256 of the weights file, the command and seed that
trained it and its metrics. `load_state` checks the hash before unpickling anything
(`torch.load(weights_only=True)`). Nothing is ever downloaded: a missing or corrupt file is a
ModelError saying how to restore or retrain it. The folder is the repository's models/ unless the
environment variable PERIMETER_MODELS_DIR names another one.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
from datetime import datetime, timezone
from pathlib import Path

import torch

from .errors import ModelError
from .state import write_atomically

MODELS_DIR_ENV = 'PERIMETER_MODELS_DIR'


def default_models_dir() -> Path:
    """$PERIMETER_MODELS_DIR, else the repository's models/ folder (editable install)."""
    if os.environ.get(MODELS_DIR_ENV):
        return Path(os.environ[MODELS_DIR_ENV])
    return Path(__file__).resolve().parents[4] / 'models'


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open('rb') as stream:
        for block in iter(lambda: stream.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(name: str, models_dir: Path | None, retrain: str) -> dict:
    """`<models_dir>/<name>.manifest.json` as a dict; `retrain` is the command that rebuilds it (for messages).

    Raises:
        ModelError: the manifest is missing, unreadable or lacks file / sha256 / architecture.
    """
    models_dir = default_models_dir() if models_dir is None else Path(models_dir)
    path = models_dir / f'{name}.manifest.json'
    if not path.is_file():
        raise ModelError(f'model manifest {path} not found: train one with `{retrain}`, or point '
                         f'${MODELS_DIR_ENV} at the folder holding {name}.pt and {name}.manifest.json')
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ModelError(f'model manifest {path} is unreadable ({err}): restore it from git') from err
    for key in ('file', 'sha256', 'architecture'):
        if key not in manifest:
            raise ModelError(f"manifest {path} lacks '{key}': rewrite it with `{retrain}`")
    return manifest


def load_state(name: str, models_dir: Path | None, retrain: str) -> tuple[dict, dict]:
    """(manifest, state dict) of model `name`, the weights checked against the manifest's sha256.

    Raises:
        ModelError: manifest or weights missing, hash mismatch (corrupt or replaced file) or unreadable weights.
    """
    models_dir = default_models_dir() if models_dir is None else Path(models_dir)
    manifest = read_manifest(name, models_dir, retrain)
    weights_path = models_dir / manifest['file']
    if not weights_path.is_file():
        raise ModelError(f'weights {weights_path} not found (named by {name}.manifest.json): restore them with '
                         f'`git checkout -- models/`, or retrain with `{retrain}`')
    actual = sha256_of(weights_path)
    if actual != manifest['sha256']:
        raise ModelError(f'weights {weights_path} are corrupt: sha256 {actual[:12]}... does not match the '
                         f"manifest's {str(manifest['sha256'])[:12]}...; restore the file or retrain with `{retrain}`")
    try:
        state = torch.load(weights_path, map_location='cpu', weights_only=True)
    except Exception as err:  # pickle / zip errors of a file that matches its hash but is not a state dict
        raise ModelError(f'cannot read weights {weights_path} ({err}): retrain with `{retrain}`') from err
    return manifest, state


def load_checkpoint(path: Path, device: str | torch.device = 'cpu') -> dict:
    """A training checkpoint (plain tensors, numbers, strings, lists and dicts) read with
    `weights_only=True`: a file that holds anything else (a planted pickle) is refused, never run.

    Raises:
        ModelError: unreadable, or not a plain checkpoint.
    """
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # pickle.UnpicklingError for a non-plain object, zip / EOF errors for a torn file
        raise ModelError(f'refusing the checkpoint {path}: it is not a plain checkpoint of tensors and numbers '
                         f'({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ""}); delete it to '
                         'start over, or train into another run directory') from err


def _torch_bytes(state: dict) -> bytes:
    buf = io.BytesIO()
    torch.save(state, buf)
    return buf.getvalue()


def save_checkpoint(state: dict, path: Path) -> None:
    """Write a training checkpoint atomically (core.state.write_atomically)."""
    write_atomically(path, _torch_bytes(state))


def write_model_files(weights_path: Path, state: dict, manifest: dict) -> dict:
    """Write the weights (a state dict of plain tensors) and, beside them, `<stem>.manifest.json`
    (`manifest` with the file name, sha256 and size added), each atomically: a crash between the two
    leaves weights whose hash the old manifest refuses, never a torn file. Returns the manifest."""
    data = _torch_bytes(state)
    manifest = {**manifest, 'file': weights_path.name, 'sha256': hashlib.sha256(data).hexdigest(),
                'size_bytes': len(data)}
    write_atomically(weights_path, data)
    write_atomically(weights_path.with_name(f'{weights_path.stem}.manifest.json'), json.dumps(manifest, indent=1) + '\n')
    return manifest


def save_model(model: torch.nn.Module, name: str, models_dir: Path, architecture: dict, **fields) -> Path:
    """Write `<models_dir>/<name>.pt` (state dict only) and its manifest (architecture, sha256, size,
    torch version, time and the given fields, e.g. command, seed, metrics); returns the .pt path."""
    weights_path = Path(models_dir) / f'{name}.pt'
    state = {k: v.detach().to('cpu').contiguous() for k, v in model.state_dict().items()}
    write_model_files(weights_path, state, {
        'name': name, 'architecture': architecture, **fields, 'torch': torch.__version__,
        'created_utc': datetime.now(timezone.utc).isoformat(timespec='seconds')})
    return weights_path
