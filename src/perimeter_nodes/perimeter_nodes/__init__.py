"""perimeter: room perimeter estimation from a posed camera stream (DeepPerimeter).

OpenMP threads (Open3D, torch) that busy-wait starve the other nodes of the graph on a small
CPU: measured on 2 cores under load, TSDF integration went from 41 ms to 5 ms a frame with
passive waiting. It is the default here unless the environment says otherwise.
"""
import os as _os

_os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

__version__ = '0.1.0'
