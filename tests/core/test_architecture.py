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
