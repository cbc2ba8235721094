"""Saved node state on disk: atomic writes (temporary file, fsync, rename) and the one error a
missing, unreadable or corrupt state file raises."""
from __future__ import annotations

import os
from pathlib import Path

from .errors import PerimeterError


class StateError(PerimeterError):
    """A saved state is missing, unreadable or corrupt; the message names the file and what to do."""


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` so that a reader (or a restart after a crash mid-write) sees either
    the old file or the new one, never a partial file. Parent folders are created."""
    path = Path(path).expanduser()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
        with open(tmp, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        raise StateError(f'cannot write the state file {path}: {err}; check that state_dir is writable') from err
    return path


def read_state_bytes(path: str | Path) -> bytes:
    """The bytes of a state file; StateError saying what to do when it is missing or unreadable."""
    path = Path(path).expanduser()
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise StateError(f'no saved state at {path}: call ~/save first, or set state_dir to the folder '
                         'of an earlier save') from None
    except OSError as err:
        raise StateError(f'cannot read the state file {path}: {err}') from err
