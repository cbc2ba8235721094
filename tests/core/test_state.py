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
