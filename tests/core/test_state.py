"""State files: atomic, durable, and nothing left behind by a failed or interrupted write."""
import os

import pytest

from perimeter_nodes.core import state
from perimeter_nodes.core.state import StateError, atomic_write_bytes


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = atomic_write_bytes(tmp_path / 'map.npz', b'old')
    def full_disk(fd):
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr(state.os, 'fsync', full_disk)
    with pytest.raises(StateError, match='No space left.*writable and has space'):
        atomic_write_bytes(path, b'new')
    assert path.read_bytes() == b'old'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['map.npz']


def test_the_folder_is_synced_after_the_rename_and_dead_writers_temporaries_removed(tmp_path, monkeypatch):
    dead = tmp_path / '.map.npz.999999999.tmp'        # a writer that died mid-write
    dead.write_bytes(b'partial')
    other = tmp_path / '.other.npz.999999999.tmp'      # another file's: left alone
    other.write_bytes(b'partial')
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(state.os, 'fsync', lambda fd: (synced.append(os.path.isdir(f'/proc/self/fd/{fd}')
                                                                     and os.readlink(f'/proc/self/fd/{fd}')),
                                                       real_fsync(fd)))
    atomic_write_bytes(tmp_path / 'map.npz', b'data')
    assert str(tmp_path) in synced                       # the folder, after the file
    assert not dead.exists() and other.exists()
    assert (tmp_path / 'map.npz').read_bytes() == b'data'


def test_the_command_outputs_and_model_files_are_written_atomically(tmp_path, monkeypatch):
    """perimeter.json, the picture, exports and trained weights: a write that fails part-way leaves
    the previous file whole (they were written in place once, torn by a full disk or a kill)."""
    import json

    import numpy as np
    import torch

    from perimeter_nodes.cli import main as cli
    from perimeter_nodes.core.io.report import plot_topdown, write_perimeter_json
    from perimeter_nodes.core.perimeter.estimator import estimate_perimeter
    from perimeter_nodes.core.weights import save_model
    square_n2 = np.array([[0, 0], [4, 0], [4, 3], [0, 3]], float)
    t = np.linspace(0, 1, 200)[:, None]
    points = np.vstack([np.hstack([a + t * (b - a), np.full((200, 1), z)])
                        for a, b in zip(square_n2, np.roll(square_n2, -1, axis=0)) for z in (0.5, 1.5)])
    estimate = estimate_perimeter(points)
    out = tmp_path / 'perimeter.json'
    write_perimeter_json(out, estimate, stamp_ns=1, frames_in=1, keyframes_used=1, timings_ms={})
    plot_topdown(tmp_path / 'perimeter.png', wall_points_n3=points, polygon_n2=estimate.polygon_n2)
    assert cli(['export', str(out), '--format', 'geojson']) == 0
    model = torch.nn.Linear(2, 2)
    weights = save_model(model, 'tiny', tmp_path / 'models', {'kind': 'linear'})
    before = {p.name: p.read_bytes() for p in tmp_path.rglob('*') if p.is_file()}

    def full_disk(fd):
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr(state.os, 'fsync', full_disk)
    with pytest.raises(OSError, match='No space left'):
        write_perimeter_json(out, estimate, stamp_ns=2, frames_in=2, keyframes_used=2, timings_ms={})
    with pytest.raises(OSError):
        plot_topdown(tmp_path / 'perimeter.png', wall_points_n3=points, polygon_n2=estimate.polygon_n2)
    with pytest.raises(OSError):
        save_model(torch.nn.Linear(2, 2), 'tiny', tmp_path / 'models', {'kind': 'linear'})
    assert cli(['export', str(out), '--format', 'geojson']) == 2      # a clear error, no traceback
    after = {p.name: p.read_bytes() for p in tmp_path.rglob('*') if p.is_file()}
    assert after == before                               # every file whole, no temporaries left
    manifest = json.loads((weights.parent / 'tiny.manifest.json').read_text())
    assert manifest['file'] == 'tiny.pt' and manifest['size_bytes'] == weights.stat().st_size
