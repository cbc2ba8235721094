"""The graph's parameter file (`config/perimeter.yaml`, one `ros__parameters` block per node):
finding it, reading it, and writing a copy with overrides for a run."""
from __future__ import annotations

from pathlib import Path

import yaml

from ..core.errors import ConfigError


def default_params_path() -> Path:
    """config/perimeter.yaml of the source tree (editable install) or of the ament share folder."""
    local = Path(__file__).resolve().parents[2] / 'config' / 'perimeter.yaml'
    if local.is_file():
        return local
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = Path(get_package_share_directory('perimeter_nodes')) / 'config' / 'perimeter.yaml'
    except Exception as err:  # PackageNotFoundError or a missing ament index
        raise ConfigError(f'cannot find config/perimeter.yaml ({err}); pass --params FILE') from err
    return shared


def load_params(path: Path | None = None) -> dict:
    """{node_name: {param: value}} from a ROS 2 params file."""
    path = Path(path) if path is not None else default_params_path()
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f'cannot read params file {path}: {err}') from err
    if not isinstance(data, dict):
        raise ConfigError(f'params file {path} must map node names to ros__parameters blocks')
    out = {}
    for node, block in data.items():
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters', {}), dict):
            raise ConfigError(f"params file {path}: block '{node}' needs a 'ros__parameters' mapping")
        out[str(node).lstrip('/')] = dict(block.get('ros__parameters') or {})
    return out


def write_params(params: dict, path: Path, overrides: dict | None = None, common: dict | None = None) -> Path:
    """Write {node: {param: value}} as a params file; `overrides` per node and `common` to all."""
    merged = {node: dict(values) for node, values in params.items()}
    for node, values in (overrides or {}).items():
        merged.setdefault(node, {}).update(values)
    for node in merged:
        merged[node].update(common or {})
    path.write_text(yaml.safe_dump({n: {'ros__parameters': v} for n, v in merged.items()}, sort_keys=False))
    return path
