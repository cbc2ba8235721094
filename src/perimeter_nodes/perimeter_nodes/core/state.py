"""Files on disk written atomically (temporary file, fsync, rename, fsync of the folder), so that a
reader, or a restart after a crash or power loss, sees the old file or the new one, never a part;
and the one error a missing, unreadable or corrupt state file raises."""
from __future__ import annotations

import os
from pathlib import Path

from .errors import PerimeterError


class StateError(PerimeterError):
    """A saved state is missing, unreadable or corrupt; the message names the file and what to do."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:                 # alive, another user's
        return True
    return True


def _remove_stale_temporaries(path: Path) -> None:
    """Temporary files of `path` left by processes that died mid-write."""
    for tmp in path.parent.glob(f'.{path.name}.*.tmp'):
        pid = tmp.name[len(path.name) + 2:-len('.tmp')]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            tmp.unlink(missing_ok=True)


def write_atomically(path: str | Path, data: bytes | str) -> Path:
    """Write `data` (str as UTF-8) to `path` atomically (module docstring); parent folders are
    created; a failed write raises OSError and leaves no temporary file behind."""
    path = Path(path).expanduser()
    data = data.encode() if isinstance(data, str) else data
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_temporaries(path)
        with open(tmp, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        folder = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)        # the rename itself survives a power loss
        finally:
            os.close(folder)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """`write_atomically` for a node's state file: StateError saying what to do when it fails."""
    try:
        return write_atomically(path, data)
    except OSError as err:
        raise StateError(f'cannot write the state file {Path(path).expanduser()}: {err}; check that state_dir is '
                         'writable and has space') from err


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
