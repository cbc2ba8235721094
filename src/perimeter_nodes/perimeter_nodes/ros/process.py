"""The node process's side of supervision (no rclpy): die with the supervisor that started it."""
from __future__ import annotations

import os
import signal
import sys

DIE_WITH_PARENT_ENV = 'PERIMETER_DIE_WITH_PARENT'     # set by the supervisor to its pid
_PR_SET_PDEATHSIG = 1


def die_with_supervisor() -> None:
    """Called by a node process at start: when its supervisor asked for it (DIE_WITH_PARENT_ENV holds
    the supervisor's pid), ask Linux to SIGTERM this process when the supervisor dies, so that a
    supervisor killed with SIGKILL leaves no orphaned nodes behind. Done in the child itself rather
    than in a preexec_fn, which is unsafe in the supervisor's multi-threaded (DDS) process; a
    supervisor that died before this call is caught by its pid no longer being the parent's."""
    parent = os.environ.pop(DIE_WITH_PARENT_ENV, None)
    if parent is None or not sys.platform.startswith('linux'):
        return
    import ctypes
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):  # the supervisor's own clean stop still applies
        return
    if os.getppid() != int(parent):
        raise SystemExit(f'the supervisor (pid {parent}) exited before this node started')
