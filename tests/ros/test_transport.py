"""The graph's Fast DDS profile: installed unless the user's environment decides, and in force in
every process that imports the nodes (its 64 MiB shared-memory segment exists once a node does)."""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

from perimeter_nodes.ros import transport

PROBE = r'''
import os
def segments():
    return {f for f in os.listdir('/dev/shm') if f.startswith('fastrtps_') and not f.endswith('_el')
            and 'port' not in f}
import perimeter_nodes.ros
import rclpy
before = segments()
rclpy.init()
node = rclpy.create_node('transport_probe')
print(max([os.path.getsize('/dev/shm/' + f) for f in segments() - before] or [0]))
node.destroy_node()
rclpy.shutdown()
'''


def _largest_new_segment(env: dict) -> int:
    out = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.strip().splitlines()[-1])


def test_the_shipped_profile_is_valid_and_carries_a_vga_frame_in_one_segment():
    root = ET.parse(transport.PROFILE_PATH).getroot()
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    sizes = [int(e.text) for e in root.iterfind('.//p:transport_descriptor/p:segment_size', ns)]
    assert sizes == [transport.SEGMENT_BYTES] and transport.SEGMENT_BYTES > 640 * 480 * 4 * 2
    participant = root.find('p:participant', ns)
    assert participant.get('is_default_profile') == 'true'


def test_the_users_profile_another_rmw_or_a_small_dev_shm_leave_the_environment_alone(monkeypatch):
    env = {'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}
    assert transport.install_profile(env).startswith('/etc/mine.xml') and 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env
    env = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert 'cyclone' in transport.install_profile(env) and 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env
    monkeypatch.setattr(transport, '_shm_free_bytes', lambda: 64 * 2**20)
    env = {}
    assert '--shm-size' in transport.install_profile(env) and env == {}
    monkeypatch.setattr(transport, '_shm_free_bytes', lambda: 8 * 2**30)
    assert transport.install_profile(env) == str(transport.PROFILE_PATH) == env['FASTRTPS_DEFAULT_PROFILES_FILE']


def test_a_process_of_the_graph_runs_with_the_shipped_segment_and_a_users_profile_wins(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in transport.PROFILE_ENV}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID='87')
    assert _largest_new_segment(env) >= transport.SEGMENT_BYTES
    own = tmp_path / 'own.xml'
    own.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n'
                   '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(own)
    assert 0 < _largest_new_segment(env) < transport.SEGMENT_BYTES
