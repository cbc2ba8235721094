"""The core never imports rclpy (directly or through what it imports)."""
import ast
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / 'src' / 'perimeter_nodes' / 'perimeter_nodes' / 'core'


def test_no_rclpy_import_statement_in_core():
    offenders = []
    for path in CORE.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ''] if isinstance(node, ast.ImportFrom) else []
            if any(n.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'sensor_msgs', 'geometry_msgs') for n in names):
                offenders.append(str(path.relative_to(CORE)))
    assert offenders == []


def test_importing_all_of_core_loads_no_rclpy():
    modules = ['perimeter_nodes.core.' + '.'.join(p.relative_to(CORE).with_suffix('').parts)
               for p in CORE.rglob('*.py') if p.name != '__init__.py']
    code = ('import importlib, sys\n'
            f'for name in {modules!r}: importlib.import_module(name)\n'
            'bad = [m for m in sys.modules if m.split(".")[0] == "rclpy"]\n'
            'print(bad); sys.exit(1 if bad else 0)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


PACKAGE = CORE.parent
# what each layer may import of the package (besides itself): the core nothing; nodes the core;
# the launch code the nodes' DDS environment; the harness plays to nodes it may start in-process
LAYERS = {'core': set(), 'ros': {'core'}, 'launch': {'core', 'ros'}, 'harness': {'core', 'ros', 'launch'}}
# stage internals: outside the core, only through the stage classes (core.pipeline and its stages)
STAGE_INTERNALS = {'NeighbourStore', 'ConsistencyFilter', 'make_depth_estimator', 'estimate_depth_classical',
                   'estimate_depth_network', 'GeometricSegmenter', 'NetworkSegmenter', 'load_segmentation_model',
                   'TsdfFuser', 'WallMap', 'WallCompleter', 'FloorScanMap', 'scan_from_labels'}


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, names) of each import of a package file, relative imports resolved to package paths."""
    package = path.relative_to(PACKAGE.parent).with_suffix('').parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = list(package[:len(package) - node.level + 1]) if node.level else []
            module = '.'.join(base + ([node.module] if node.module else []))
            out.append((module, [a.name for a in node.names]))
    return out


def test_each_layer_imports_only_the_layers_below_it():
    offenders = []
    for layer, allowed in LAYERS.items():
        for path in (PACKAGE / layer).rglob('*.py'):
            for module, _ in _imports(path):
                parts = module.split('.')
                if parts[0] == 'perimeter_nodes' and len(parts) > 1 and parts[1] != layer and \
                        parts[1] not in allowed:
                    offenders.append(f'{path.relative_to(PACKAGE)} imports {module}')
    assert offenders == []


def test_no_stage_is_re_implemented_outside_the_core():
    """Nodes, commands and the harness reach a stage through its class (StereoDepth, Labeller,
    WallFusion, Pipeline), never through the parts those compose."""
    offenders = []
    for layer in ('ros', 'commands', 'harness', 'launch'):
        for path in (PACKAGE / layer).rglob('*.py'):
            for module, names in _imports(path):
                used = STAGE_INTERNALS.intersection(names)
                if used:
                    offenders.append(f'{path.relative_to(PACKAGE)} imports {sorted(used)} from {module}')
    assert offenders == []
