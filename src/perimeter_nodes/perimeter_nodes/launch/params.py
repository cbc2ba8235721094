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


def reference_path() -> Path:
    """docs/parameters.md of the source tree."""
    return Path(__file__).resolve().parents[4] / 'docs' / 'parameters.md'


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


# Where the graph runs a parameter at another value than its default, and why. config/perimeter.yaml
# is written from the nodes' declarations with these (`perimeter params --write`).
GRAPH_CHOICES = {
    'perimeter_estimator': {
        'n_points': (2560, 'the sparse walls of RGB-only clouds need more points than the paper\'s 1280 '
                           '(docs/benchmarks.md); the shipped ClusterNet was trained at 1280'),
        'rooms_scan': (True, "the fuser's wall points are a camera scan of wall-labelled surfaces, whose wall tops "
                             'may not have been seen'),
    },
}
# each node's example of a QoS override in the params file: (the parameter naming an output, its QoS)
_QOS_EXAMPLES = {'mvs_depth': ('output_topic', 'stream_qos'), 'wall_seg': ('output_topic', 'stream_qos'),
                 'tsdf_fuser': ('output_topic', 'latched_qos'), 'perimeter_estimator': ('polygon_topic', 'latched_qos')}
# set by whoever starts a node (`perimeter launch` passes autostart:=false), not by the params file
_NOT_IN_FILE = ('autostart',)


def node_parameters() -> dict[str, list[tuple[str, object, str, str, bool]]]:
    """{node: [(name, default, description, allowed, read_only)]} as each node of the graph declares
    them (made unconfigured in a context of its own, on a local domain of its own)."""
    import importlib
    import os
    import random

    import rclpy
    from rclpy.parameter import Parameter

    from ..ros.base import READ_ONLY_NOTE, GraphNode
    from .supervisor import NODES

    def node_class(name: str) -> type:
        module = importlib.import_module(f'perimeter_nodes.ros.{name}')
        return next(v for v in vars(module).values() if isinstance(v, type) and issubclass(v, GraphNode)
                    and v.__module__ == module.__name__)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random.randint(150, 230))
    out = {}
    try:
        for name in NODES:
            node = node_class(name)(context=context, parameter_overrides=[Parameter('autostart', value=False)])
            try:
                rows = []
                for param_name, default in node.declared_defaults.items():
                    d = node.describe_parameter(param_name)
                    allowed = (f'[{d.floating_point_range[0].from_value:g}, {d.floating_point_range[0].to_value:g}]'
                               if d.floating_point_range else
                               f'[{d.integer_range[0].from_value}, {d.integer_range[0].to_value}]'
                               if d.integer_range else d.additional_constraints)
                    rows.append((param_name, default, d.description.removesuffix(READ_ONLY_NOTE), allowed,
                                 d.read_only))
                out[name] = rows
            finally:
                node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return out


def _yaml_value(value: object) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=1000).strip().removesuffix('...').strip()


def params_yaml(parameters: dict) -> str:
    """config/perimeter.yaml: every parameter of every node, at the value the graph runs it at
    (its default, or GRAPH_CHOICES), each with its description as a comment."""
    lines = ['# Parameters of the perimeter node graph, one block per node: every parameter at the value the graph',
             '# runs it at. Written by `perimeter params --write` from the nodes\' declarations (their defaults are',
             '# the core config dataclasses\'); edit a copy, or pass your own file after this one',
             '# (`perimeter launch --params config/perimeter.yaml --params mine.yaml`: a later file wins).']
    for node, rows in parameters.items():
        lines += ['', f'{node}:', '  ros__parameters:']
        choices = GRAPH_CHOICES.get(node, {})
        for name, default, description, allowed, read_only in rows:
            if name in _NOT_IN_FILE:
                continue
            value = default
            note = f'{description}{f" {allowed}" if allowed else ""}{"" if read_only else " (runtime)"}'
            if name in choices:
                value, why = choices[name]
                note += f'; default {_yaml_value(default)}, here {_yaml_value(value)}: {why}'
            lines += [f'    # {note}', f'    {name}: {_yaml_value(value)}']
        lines += _qos_example(node, {name: default for name, default, *_ in rows})
    return '\n'.join(lines) + '\n'


def _qos_example(node: str, defaults: dict) -> list[str]:
    from ..ros import qos
    topic_param, profile_name = _QOS_EXAMPLES[node]
    profile = getattr(qos, profile_name)()
    policies = ', '.join(f'{kind}: {getattr(profile, kind).name.lower()}' for kind in
                         ('reliability', 'durability', 'history'))
    return ['    # QoS of any publisher or subscription, read at start (docs/operations.md "QoS"), e.g. this '
            "output's defaults:", '    # qos_overrides:', f'    #   {defaults[topic_param]}:',
            f'    #     publisher: {{{policies}, depth: {profile.depth}}}']


def params_markdown(parameters: dict) -> str:
    """docs/parameters.md: a table per node."""
    lines = ['# Parameters', '',
             'Every parameter of every node, as the node declares it (written by `perimeter params --write`; a '
             'test keeps it current). Defaults come from the core config dataclasses; `config/perimeter.yaml` holds '
             'the values the graph runs. "runtime": a change while the node runs takes effect (at once, or at the '
             'next configure transition); the others are read-only at runtime: set them in the params file.']
    for node, rows in parameters.items():
        lines += ['', f'## {node}', '', '| parameter | default | allowed | runtime | description |',
                  '|---|---|---|---|---|']
        for name, default, description, allowed, read_only in rows:
            cell = description.replace('|', '\\|')
            shown = _yaml_value(default)
            lines.append(f'| `{name}` | `{shown}` | {allowed.replace("|", chr(92) + "|")} | '
                         f'{"" if read_only else "yes"} | {cell} |')
    return '\n'.join(lines) + '\n'
