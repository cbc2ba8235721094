"""Thin rclpy nodes: message conversion, parameters, QoS; all work is done by the core.

The ROS 2 wheels find their ament index only through AMENT_PREFIX_PATH pointing at the virtual
environment, so it is set here, before rclpy is imported by any node module; so is the Fast DDS
profile of the graph (transport.py), before any participant is made.
"""
import os as _os
import sys as _sys

if _sys.prefix not in _os.environ.get('AMENT_PREFIX_PATH', '').split(_os.pathsep):
    _os.environ['AMENT_PREFIX_PATH'] = _os.pathsep.join(
        p for p in (_sys.prefix, _os.environ.get('AMENT_PREFIX_PATH', '')) if p)

from . import transport as _transport  # noqa: E402  (after the environment above)

DDS_PROFILE = _transport.install_profile()
