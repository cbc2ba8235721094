"""`perimeter launch`: the nodes come up on live topics through their lifecycle in pipeline order,
a killed node is restarted and brought up again, Ctrl-C stops all."""
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

pytestmark = pytest.mark.ros


def test_launch_restarts_a_killed_node_and_stops_cleanly(ros_node, wait_for):
    from diagnostic_msgs.msg import DiagnosticArray
    tester = ros_node
    seen, states = {}, {}

    def on_diagnostics(msg):
        for s in msg.status:
            seen[s.name] = time.monotonic()
            states[s.name] = {kv.key: kv.value for kv in s.values}.get('lifecycle_state')
    tester.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    proc = subprocess.Popen([sys.executable, '-m', 'perimeter_nodes.cli', 'launch', '--nodes', 'wall_seg',
                             'perimeter_estimator'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    reader = threading.Thread(target=lambda: [lines.append(line) for line in proc.stdout], daemon=True)
    reader.start()
    try:
        assert wait_for(lambda: sum('started' in line for line in lines) == 2, 30), lines
        pids = {m.group(1): int(m.group(2)) for line in lines
                for m in [re.search(r'started (\w+) \(pid (\d+)\)', line)] if m}
        assert wait_for(lambda: any('2 of 2 nodes active' in line for line in lines), 90), lines
        active = [m.group(1) for line in lines for m in [re.search(r'\] (\w+) active \(', line)] if m]
        assert active == ['wall_seg', 'perimeter_estimator']  # pipeline order
        assert wait_for(lambda: set(pids) <= set(seen), 60), seen  # both nodes publish /diagnostics
        assert wait_for(lambda: all(states.get(n) == 'active' for n in pids), 10), states
        os.kill(pids['wall_seg'], signal.SIGKILL)
        assert wait_for(lambda: any('wall_seg exited' in line and 'restarting' in line for line in lines), 30), lines
        assert wait_for(lambda: sum('started wall_seg' in line for line in lines) == 2, 30), lines
        assert wait_for(lambda: sum('] wall_seg active' in line for line in lines) == 2, 90), lines
        restarted = time.monotonic()
        assert wait_for(lambda: seen['wall_seg'] > restarted, 60)  # the new wall_seg is up
        assert wait_for(lambda: seen['wall_seg'] > restarted and states['wall_seg'] == 'active', 10), states
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        reader.join(timeout=5)
        assert any('shutting down' in line for line in lines)
        for pid in pids.values():
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)
    finally:
        if proc.poll() is None:
            proc.kill()  # its nodes get SIGTERM from the kernel (PR_SET_PDEATHSIG)


def test_nodes_do_not_outlive_a_killed_supervisor(wait_for):
    proc = subprocess.Popen([sys.executable, '-m', 'perimeter_nodes.cli', 'launch', '--nodes', 'wall_seg'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    pid = int(re.search(r'pid (\d+)', line).group(1))
    proc.kill()
    proc.wait(timeout=10)

    def gone():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False
    assert wait_for(gone, 30)
