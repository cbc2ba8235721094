"""Process supervision for the node graph (no `ros2 launch` in the wheels): start each node in
its own process, restart one that dies (logged, with a back-off), forward shutdown, and stop all
cleanly (SIGINT, then SIGTERM, then SIGKILL)."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

NODES = ('mvs_depth', 'wall_seg', 'tsdf_fuser', 'perimeter_estimator')
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child, before exec: ask Linux to SIGTERM this process when its parent dies, so that
    a supervisor killed with SIGKILL leaves no orphaned nodes behind."""
    import ctypes
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):  # not Linux: the supervisor's own clean stop still applies
        pass


@dataclass
class NodeProcess:
    name: str
    argv: list[str]
    log_path: Path | None = None
    process: subprocess.Popen | None = None
    restarts: int = 0
    started_at: float = 0.0
    die_with_parent: bool = False  # Linux: SIGTERM when the supervisor dies (only from a process without threads)
    _log: object = field(default=None, repr=False)

    def start(self) -> None:
        if self.log_path is not None and self._log is None:
            self._log = self.log_path.open('ab')
        out = self._log if self._log is not None else None
        self.process = subprocess.Popen(self.argv, stdout=out, stderr=subprocess.STDOUT if out else None,
                                        preexec_fn=_die_with_parent if self.die_with_parent
                                        and sys.platform.startswith('linux') else None)
        self.started_at = time.monotonic()

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


def node_argv(node: str, params_file: Path | None, extra_ros_args: list[str] = ()) -> list[str]:
    """Command line that runs one node of the graph with the current interpreter."""
    argv = [sys.executable, '-m', f'perimeter_nodes.ros.{node}', '--ros-args']
    if params_file is not None:
        argv += ['--params-file', str(params_file)]
    return argv + list(extra_ros_args)


class Supervisor:
    """Runs `NodeProcess`es; `poll()` restarts the dead ones (when `restart`) and reports them."""

    def __init__(self, processes: list[NodeProcess], restart: bool = True, min_uptime_s: float = 2.0,
                 log=print):
        self.processes = processes
        self.restart = restart
        self.min_uptime_s = min_uptime_s
        self.log = log

    def start(self) -> None:
        for p in self.processes:
            p.start()
            self.log(f'[supervisor] started {p.name} (pid {p.process.pid})')

    def poll(self) -> list[str]:
        """Check every process; restart the dead ones. Returns the names that had died."""
        died = []
        for p in self.processes:
            if p.alive():
                continue
            died.append(p.name)
            code = p.process.returncode if p.process else None
            if not self.restart:
                continue
            # back off when a node dies right after starting, so a broken config does not spin
            if time.monotonic() - p.started_at < self.min_uptime_s:
                time.sleep(self.min_uptime_s)
            p.restarts += 1
            self.log(f'[supervisor] {p.name} exited with code {code}; restarting (restart #{p.restarts})')
            p.start()
            self.log(f'[supervisor] started {p.name} (pid {p.process.pid})')
        return died

    def stop(self, timeout_s: float = 10.0) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            live = [p for p in self.processes if p.alive()]
            if not live:
                break
            for p in live:
                p.process.send_signal(sig)
            deadline = time.monotonic() + timeout_s
            for p in live:
                try:
                    p.process.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for p in self.processes:
            p.close_log()
