import sys
import time

import pytest
import yaml

from perimeter_nodes.core.errors import ConfigError
from perimeter_nodes.launch.params import default_params_path, load_params, write_params
from perimeter_nodes.launch.supervisor import NODES, NodeProcess, Supervisor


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


class FakeLifecycle:
    """Stands in for LifecycleManager: records bring-ups; `refuse` names fail until `refusals` run out."""

    def __init__(self, refuse=(), refusals=1):
        self.calls, self.refuse, self.refusals = [], set(refuse), refusals

    def bring_up(self, name, abort):
        from perimeter_nodes.launch.supervisor import LifecycleError
        self.calls.append(name)
        if abort():
            raise LifecycleError(abort())
        if name in self.refuse and self.refusals > 0:
            self.refusals -= 1
            raise LifecycleError(f'{name} failed to configure and is unconfigured')
        return 0.01


def _sleeper(name):
    return NodeProcess(name, [sys.executable, '-c', 'import time; time.sleep(60)'])


def test_supervisor_brings_nodes_up_in_order_and_again_after_a_restart():
    procs = [_sleeper(n) for n in NODES]
    messages, lifecycle = [], FakeLifecycle()
    sup = Supervisor(procs, min_uptime_s=0.1, log=messages.append, lifecycle=lifecycle)
    try:
        sup.start()
        assert lifecycle.calls == list(NODES)
        assert '[supervisor] 4 of 4 nodes active' in messages[-1]
        procs[1].process.kill()
        procs[1].process.wait()
        assert sup.poll() == ['wall_seg']
        assert lifecycle.calls == [*NODES, 'wall_seg'] and procs[1].alive()
        assert any(m.startswith('[supervisor] wall_seg active') for m in messages[-2:])
    finally:
        sup.stop(timeout_s=5)


def test_a_node_that_fails_to_come_up_is_stopped_and_restarted():
    proc = _sleeper('wall_seg')
    messages, lifecycle = [], FakeLifecycle(refuse={'wall_seg'})
    sup = Supervisor([proc], min_uptime_s=0.1, log=messages.append, lifecycle=lifecycle)
    try:
        sup.start()
        assert not proc.alive()
        assert any('wall_seg was not brought up: wall_seg failed to configure' in m for m in messages)
        assert '[supervisor] 0 of 1 nodes active' in messages[-1]
        assert sup.poll() == ['wall_seg'] and proc.restarts == 1 and proc.alive()
        assert lifecycle.calls == ['wall_seg', 'wall_seg']
    finally:
        sup.stop(timeout_s=5)


def test_a_bring_up_is_abandoned_when_stopping_or_when_the_node_exits():
    exits = NodeProcess('exits', [sys.executable, '-c', 'import sys; sys.exit(4)'])
    messages = []
    sup = Supervisor([exits], restart=False, log=messages.append, lifecycle=FakeLifecycle())
    exits.start()
    exits.process.wait()
    assert not sup._bring_up(exits)
    assert messages == ['[supervisor] exits was not brought up: exits exited with code 4 during its bring-up']
    sup.stopping = True
    assert sup.poll() == ['exits'] and exits.restarts == 0
