"""Point-cloud files: .ply and .pcd (through open3d), .npy (array) and .bin (raw float32 rows of
x y z or x y z r g b). Output: (n, 3) points in metres, z up; non-finite rows dropped."""
from __future__ import annotations

import contextlib
import ctypes
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np

from ..errors import InputError

DEFAULT_MAX_BYTES = 2 * 1024 ** 3
SUPPORTED_SUFFIXES = ('.ply', '.pcd', '.npy', '.bin')
_LIBC = ctypes.CDLL(None)     # fflush(NULL) pushes C stdio buffers out before a redirect ends


@contextlib.contextmanager
def _captured_output(sink: BinaryIO) -> Iterator[None]:
    """Redirect the process's stdout and stderr file descriptors (C++ logging too) into `sink`."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    os.dup2(sink.fileno(), 1)
    os.dup2(sink.fileno(), 2)
    try:
        yield
    finally:
        _LIBC.fflush(None)
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def _read_open3d(path: Path) -> np.ndarray:
    """Points of a .ply / .pcd file. open3d reports a failed or partial read only as a printed
    warning (and may return the points it allocated), so its output is captured and checked."""
    import open3d as o3d
    with tempfile.TemporaryFile() as sink:
        with _captured_output(sink):
            cloud = o3d.io.read_point_cloud(str(path), format='auto', print_progress=False)
        sink.seek(0)
        messages = re.sub(r'\x1b\[[0-9;]*m', '', sink.read().decode(errors='replace'))
    if 'failed' in messages.lower() or 'error' in messages.lower():
        first = next((line for line in messages.splitlines() if line.strip()), '').strip()
        raise InputError(f'{path}: open3d cannot read this {path.suffix} file ({first}); check that it is '
                         'a complete point cloud')
    return np.asarray(cloud.points, dtype=np.float64)


def _read_npy(path: Path) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, SyntaxError, UnicodeDecodeError) as err:
        raise InputError(f'{path}: not a readable .npy array ({err})') from err
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in 'fiu':
        raise InputError(f'{path}: .npy must hold a numeric array, got dtype {getattr(arr, "dtype", None)}')
    if arr.ndim != 2 or arr.shape[1] not in (3, 6):
        raise InputError(f'{path}: .npy must have shape (n, 3) or (n, 6) (x y z [r g b]), got {arr.shape}')
    return arr[:, :3].astype(np.float64)


def _colours_like(values_n3: np.ndarray) -> bool:
    """True when the values look like colours: all in [0, 1], or whole numbers in [0, 255]."""
    if not np.isfinite(values_n3).all() or values_n3.min() < 0:
        return False
    return bool(values_n3.max() <= 1.0 or (values_n3.max() <= 255 and np.all(values_n3 == np.round(values_n3))))


def _read_bin(path: Path) -> np.ndarray:
    """Raw little-endian float32 rows: x y z r g b when the value count allows six columns and the
    last three look like colours, else x y z."""
    raw = np.fromfile(path, dtype='<f4')
    if path.stat().st_size % 4 or len(raw) == 0:
        raise InputError(f'{path}: .bin must hold whole little-endian float32 values (x y z [r g b] rows), '
                         f'got {path.stat().st_size} bytes')
    if len(raw) % 6 == 0 and _colours_like(raw.reshape(-1, 6)[:, 3:]):
        return raw.reshape(-1, 6)[:, :3].astype(np.float64)
    if len(raw) % 3 == 0:
        return raw.reshape(-1, 3).astype(np.float64)
    raise InputError(f'{path}: .bin holds {len(raw)} float32 values, not a whole number of x y z [r g b] rows')


def read_cloud(path: str | Path, up: str = 'z', max_bytes: int = DEFAULT_MAX_BYTES) -> np.ndarray:
    """Points (n, 3) float64 in metres, z up, from a .ply, .pcd, .npy or .bin file.

    up: 'z' (as stored) or 'y' (y-up clouds, rotated so that y becomes z: (x, y, z) -> (x, -z, y)).
    max_bytes: files larger than this are refused before reading.
    Raises InputError for a missing, oversized, unreadable or empty file.
    """
    path = Path(path)
    if up not in ('z', 'y'):
        raise InputError(f'up axis must be "z" or "y", got {up!r}')
    if not path.is_file():
        raise InputError(f'{path}: no such file (give a .ply, .pcd, .npy or .bin point cloud)')
    size = path.stat().st_size
    if size > max_bytes:
        raise InputError(f'{path}: {size} bytes is over the limit of {max_bytes} bytes; '
                         'downsample the cloud or raise --max-bytes')
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise InputError(f'{path}: unknown point-cloud format {suffix!r}; use one of {", ".join(SUPPORTED_SUFFIXES)}')
    if size == 0:
        raise InputError(f'{path}: the file is empty')
    readers = {'.ply': _read_open3d, '.pcd': _read_open3d, '.npy': _read_npy, '.bin': _read_bin}
    points_n3 = readers[suffix](path)
    points_n3 = points_n3[np.isfinite(points_n3).all(axis=1)]
    if len(points_n3) == 0:
        raise InputError(f'{path}: no finite point in the cloud (is it empty, or not a point cloud?)')
    if up == 'y':
        points_n3 = np.column_stack([points_n3[:, 0], -points_n3[:, 2], points_n3[:, 1]])
    return points_n3


def vertical_surface_mask(points_n3: np.ndarray, neighbours: int = 30, max_abs_nz: float = 0.9) -> np.ndarray:
    """(n,) bool: the points that lie on a vertical surface (a wall, a cabinet's side), not on a
    horizontal one (floor, ceiling, a table top). Each point's normal is fitted to its `neighbours`
    nearest points (open3d; nearest, not within a radius, so that a sparse wall has its normals too);
    a point whose normal is within acos(max_abs_nz) (26 degrees) of vertical is on a horizontal
    surface."""
    import open3d as o3d
    points_n3 = np.asarray(points_n3, np.float64)
    if len(points_n3) < 3:
        return np.ones(len(points_n3), bool)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_n3))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=int(neighbours)))
    return np.abs(np.asarray(cloud.normals)[:, 2]) <= max_abs_nz


WHOLE_SCAN_HORIZONTAL_SHARE = 0.1


def without_horizontal_surfaces(points_n3: np.ndarray) -> tuple[np.ndarray, int]:
    """(the points, how many were left out): a whole scan (at least WHOLE_SCAN_HORIZONTAL_SHARE of
    its points on horizontal surfaces: its floor and ceiling) loses those points, as the stages read
    walls, and a ceiling would be a wall top everywhere; a wall cloud (a few points on table tops,
    or normals thrown by noise and stray points) is kept whole."""
    vertical_n = vertical_surface_mask(points_n3)
    n_horizontal = int((~vertical_n).sum())
    if n_horizontal < WHOLE_SCAN_HORIZONTAL_SHARE * len(points_n3):
        return points_n3, 0
    if n_horizontal > len(points_n3) - 3:
        raise InputError(f'no point lies on a vertical surface (all {len(points_n3)} are on floors or ceilings, '
                         'or too few): give the walls, or pass --keep-horizontal')
    return points_n3[vertical_n], n_horizontal
