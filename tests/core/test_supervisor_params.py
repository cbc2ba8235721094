import sys
import time

import pytest
import yaml

from perimeter_nodes.core.errors import ConfigError
from perimeter_nodes.params import default_params_path, load_params, write_params
from perimeter_nodes.supervisor import NODES, NodeProcess, Supervisor


def test_default_params_have_a_block_per_node():
    params = load_params(default_params_path())
    assert set(NODES) <= set(params)


def test_write_params_applies_overrides_and_common(tmp_path):
    out = write_params({'a': {'x': 1}}, tmp_path / 'p.yaml', overrides={'b': {'y': 2}}, common={'z': 3})
    data = yaml.safe_load(out.read_text())
    assert data == {'a': {'ros__parameters': {'x': 1, 'z': 3}}, 'b': {'ros__parameters': {'y': 2, 'z': 3}}}


def test_bad_params_file(tmp_path):
    (tmp_path / 'bad.yaml').write_text('node: [1, 2]\n')
    with pytest.raises(ConfigError, match='ros__parameters'):
        load_params(tmp_path / 'bad.yaml')


def test_supervisor_restarts_a_dead_node_and_stops_all(tmp_path):
    flaky = NodeProcess('flaky', [sys.executable, '-c', 'import sys; sys.exit(3)'], tmp_path / 'flaky.log')
    steady = NodeProcess('steady', [sys.executable, '-c', 'import time; time.sleep(60)'])
    messages = []
    sup = Supervisor([flaky, steady], min_uptime_s=0.1, log=messages.append)
    sup.start()
    deadline = time.monotonic() + 10
    while flaky.restarts < 2 and time.monotonic() < deadline:
        sup.poll()
        time.sleep(0.05)
    assert flaky.restarts >= 2 and steady.restarts == 0
    assert any('flaky exited with code 3' in m for m in messages)
    sup.stop(timeout_s=5)
    assert not steady.alive()
