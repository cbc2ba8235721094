"""Process supervision for the node graph (no `ros2 launch` in the wheels): start each node in
its own process, bring the nodes up one by one in pipeline order through their lifecycle services
(configure, then activate), restart one that dies (logged, with a back-off) and bring it up the
same way, and stop all cleanly (SIGINT, then SIGTERM, then SIGKILL)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .. import ros as _ros  # noqa: F401  (the graph's DDS environment, before rclpy makes a participant)
from ..core.errors import PerimeterError
from ..ros.process import DIE_WITH_PARENT_ENV

NODES = ('mvs_depth', 'wall_seg', 'tsdf_fuser', 'perimeter_estimator')  # pipeline order
CHANGE_STATE_RESEND_S = 8.0  # first resend of an unanswered lifecycle transition (configure loads models)


@dataclass
class NodeProcess:
    name: str
    argv: list[str]
    log_path: Path | None = None
    process: subprocess.Popen | None = None
    restarts: int = 0
    started_at: float = 0.0
    die_with_parent: bool = False  # Linux: the node gets SIGTERM when the supervisor dies (see ros.process.die_with_supervisor)
    _log: object = field(default=None, repr=False)

    def start(self) -> None:
        if self.log_path is not None and self._log is None:
            self._log = self.log_path.open('ab')
        out = self._log if self._log is not None else None
        env = dict(os.environ, **{DIE_WITH_PARENT_ENV: str(os.getpid())}) if self.die_with_parent else None
        self.process = subprocess.Popen(self.argv, stdout=out, stderr=subprocess.STDOUT if out else None, env=env)
        self.started_at = time.monotonic()

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def terminate(self, timeout_s: float = 10.0) -> None:
        """SIGTERM, then SIGKILL after `timeout_s`."""
        if not self.alive():
            return
        self.process.terminate()
        try:
            self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


def node_argv(node: str, params_files: Path | list[Path] | None, extra_ros_args: list[str] = ()) -> list[str]:
    """Command line that runs one node of the graph with the current interpreter; of several
    params files, a later one overrides an earlier one (ROS 2's rule)."""
    argv = [sys.executable, '-m', f'perimeter_nodes.ros.{node}', '--ros-args']
    files = [] if params_files is None else [params_files] if isinstance(params_files, (str, Path)) else params_files
    for path in files:
        argv += ['--params-file', str(path)]
    return argv + list(extra_ros_args)


class LifecycleError(PerimeterError):
    """A node did not reach the lifecycle state asked for; the message says which and why."""


def _never() -> str | None:
    return None


class LifecycleManager:
    """Brings nodes to active through their lifecycle_msgs services (`/<node>/get_state`,
    `/<node>/change_state`), from a small rclpy client node in this process, on the ROS domain of
    the environment. Waits up to `startup_timeout_s` for a node's services to appear and up to
    `transition_timeout_s` for each answer; `close()` when done."""

    def __init__(self, startup_timeout_s: float = 90.0, transition_timeout_s: float = 60.0):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.startup_timeout_s = float(startup_timeout_s)
        self.transition_timeout_s = float(transition_timeout_s)
        self._context = rclpy.Context()
        # no rclpy signal handlers: Ctrl-C and SIGTERM stay with the supervisor's own handlers
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node('perimeter_supervisor', context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._clients: dict[str, object] = {}

    def _call(self, srv_type, service: str, request, timeout_s: float, abort: Callable[[], str | None],
              first_resend_s: float = 1.0):
        """The service's response. The request is sent again after first_resend_s, then twice, four
        times ... as long without an answer: a request sent just as the service's endpoints match can
        get no answer (a restarted node's service also looks ready while the dead one is still known),
        and the requests sent here are safe to repeat (bring_up checks the state reached, not the
        answer)."""
        client = self._clients.get(service)
        if client is None:
            client = self._clients[service] = self._node.create_client(srv_type, service)
        deadline = time.monotonic() + timeout_s
        future, resend_at, wait_s = None, 0.0, float(first_resend_s)
        try:
            while future is None or not future.done():
                if client.service_is_ready() and time.monotonic() >= resend_at:
                    if future is not None:
                        client.remove_pending_request(future)
                        wait_s *= 2
                    future, resend_at = client.call_async(request), time.monotonic() + wait_s
                self._check(abort, deadline, f'{service} did not ' + ('appear' if future is None else 'answer')
                            + f' within {timeout_s:.0f} s')
                self._executor.spin_once(timeout_sec=0.05)
        finally:
            if future is not None and not future.done():
                client.remove_pending_request(future)
        return future.result()

    @staticmethod
    def _check(abort: Callable[[], str | None], deadline: float, timeout_message: str) -> None:
        reason = abort()
        if reason:
            raise LifecycleError(reason)
        if time.monotonic() > deadline:
            raise LifecycleError(f'{timeout_message} (is the node running, on this ROS_DOMAIN_ID?)')

    def state(self, node: str, timeout_s: float | None = None, abort: Callable[[], str | None] = _never) -> str:
        """The node's lifecycle state label ('unconfigured', 'inactive', 'active', ...)."""
        from lifecycle_msgs.srv import GetState
        timeout_s = self.startup_timeout_s if timeout_s is None else timeout_s
        return self._call(GetState, f'/{node}/get_state', GetState.Request(), timeout_s, abort).current_state.label

    def bring_up(self, node: str, abort: Callable[[], str | None] = _never) -> float:
        """Configure (if unconfigured) and activate (if inactive) `node`; LifecycleError unless it
        ends active. `abort()` returning a reason abandons the wait with that reason. Returns the
        seconds the transitions took (after the node's services first answered)."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        state = self.state(node, self.startup_timeout_s, abort)
        t0 = time.monotonic()
        for transition_id, verb, start, goal in (
                (Transition.TRANSITION_CONFIGURE, 'configure', 'unconfigured', 'inactive'),
                (Transition.TRANSITION_ACTIVATE, 'activate', 'inactive', 'active')):
            if state != start:
                continue
            request = ChangeState.Request(transition=Transition(id=transition_id))
            # a configure that loads a network takes seconds: a resend within them is refused as invalid
            self._call(ChangeState, f'/{node}/change_state', request, self.transition_timeout_s, abort,
                       first_resend_s=CHANGE_STATE_RESEND_S)
            state = self.state(node, self.transition_timeout_s, abort)
            if state != goal:
                raise LifecycleError(f'{node} failed to {verb} and is {state}; its log and /diagnostics say why')
        if state != 'active':
            raise LifecycleError(f'{node} is {state}, not active: only an unconfigured or inactive node can be '
                                 'brought up')
        return time.monotonic() - t0

    def close(self) -> None:
        import rclpy
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


class Supervisor:
    """Runs `NodeProcess`es; `poll()` restarts the dead ones (when `restart`) and reports them.

    With a `lifecycle` manager, `start()` brings the nodes up one by one in the order of `processes`
    (after starting all processes, so their start-ups overlap) and a restarted node is brought up
    again; a node that fails to come up is logged and terminated, so that `poll()` restarts it.
    Set `stopping` (e.g. from a signal handler) to abandon a bring-up in progress."""

    def __init__(self, processes: list[NodeProcess], restart: bool = True, min_uptime_s: float = 2.0,
                 log=print, lifecycle: LifecycleManager | None = None):
        self.processes = processes
        self.restart = restart
        self.min_uptime_s = min_uptime_s
        self.log = log
        self.lifecycle = lifecycle
        self.stopping = False

    def start(self) -> None:
        t0 = time.monotonic()
        for p in self.processes:
            p.start()
            self.log(f'[supervisor] started {p.name} (pid {p.process.pid})')
        if self.lifecycle is None:
            return
        active = sum(self._bring_up(p) for p in self.processes)
        if not self.stopping:
            self.log(f'[supervisor] {active} of {len(self.processes)} nodes active '
                     f'{time.monotonic() - t0:.1f} s after start')

    def _bring_up(self, p: NodeProcess) -> bool:
        def abort() -> str | None:
            if self.stopping:
                return 'shutting down'
            return None if p.alive() else f'{p.name} exited with code {p.process.returncode} during its bring-up'
        try:
            transitions_s = self.lifecycle.bring_up(p.name, abort)
        except LifecycleError as err:
            if self.stopping:
                return False
            self.log(f'[supervisor] {p.name} was not brought up: {err}')
            if p.alive():
                self.log(f'[supervisor] stopping {p.name}' + (' to restart it' if self.restart else ''))
                p.terminate()
            return False
        self.log(f'[supervisor] {p.name} active ({time.monotonic() - p.started_at:.1f} s after its start; '
                 f'configure and activate {1e3 * transitions_s:.0f} ms)')
        return True

    def poll(self) -> list[str]:
        """Check every process; restart the dead ones (and bring them up). Returns the names that had died."""
        died = []
        for p in self.processes:
            if p.alive():
                continue
            died.append(p.name)
            code = p.process.returncode if p.process else None
            if not self.restart or self.stopping:
                continue
            # back off when a node dies right after starting, so a broken config does not spin
            if time.monotonic() - p.started_at < self.min_uptime_s:
                time.sleep(self.min_uptime_s)
            p.restarts += 1
            self.log(f'[supervisor] {p.name} exited with code {code}; restarting (restart #{p.restarts})')
            p.start()
            self.log(f'[supervisor] started {p.name} (pid {p.process.pid})')
            if self.lifecycle is not None:
                self._bring_up(p)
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
