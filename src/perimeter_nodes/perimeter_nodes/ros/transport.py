"""The Fast DDS profile every process of the graph runs with.

Frames cross process boundaries between the nodes, the player and the recorder. Fast DDS's default
shared-memory segment is smaller than one VGA image, so without a profile every such message goes
over UDP loopback in 64 KiB fragments, which costs more than the stages' own work. The shipped
profile (fastdds_profile.xml) gives each participant a 64 MiB segment. It is installed in the
environment before rclpy creates a participant (perimeter_nodes.ros imports this module), so the
nodes, the harness and every child process they start share it. A profile the user names
(FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE), another RMW, or a /dev/shm too
small for the segments (a container's 64 MiB default: a full tmpfs kills a writer with SIGBUS)
leave the environment as it is; what is in use is `perimeter_nodes.ros.DDS_PROFILE`, shown in
/diagnostics.
"""
from __future__ import annotations

import os
from pathlib import Path

PROFILE_PATH = Path(__file__).with_name('fastdds_profile.xml')
PROFILE_ENV = ('FASTDDS_DEFAULT_PROFILES_FILE', 'FASTRTPS_DEFAULT_PROFILES_FILE')
SEGMENT_BYTES = 64 * 2**20
# participants of one graph on a host: 4 nodes, supervisor, player, recorder, a spare
PARTICIPANTS_PER_GRAPH = 8
SHM_DIR = '/dev/shm'


def _shm_free_bytes() -> int:
    try:
        st = os.statvfs(SHM_DIR)
    except OSError:
        return 0
    return st.f_bavail * st.f_frsize


def install_profile(environ=os.environ) -> str:
    """Point Fast DDS at the shipped profile unless something else decides; returns what is in use."""
    for name in PROFILE_ENV:
        if environ.get(name):
            return f'{environ[name]} (from {name})'
    rmw = environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if not rmw.startswith('rmw_fastrtps'):
        return f'none ({rmw})'
    needed = SEGMENT_BYTES * PARTICIPANTS_PER_GRAPH
    free = _shm_free_bytes()
    if free < needed:
        return (f'Fast DDS defaults: {SHM_DIR} has {free / 2**20:.0f} MiB free, the shipped profile needs '
                f'{needed / 2**20:.0f} MiB (give the container a larger /dev/shm, e.g. docker --shm-size=1g)')
    environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILE_PATH)
    return str(PROFILE_PATH)

