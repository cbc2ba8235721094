"""What every node of the graph shares: declared parameters, rate-limited warnings with counts,
per-stage timing, the frame-done topic used for flow control, and /diagnostics."""
from __future__ import annotations

import time
import traceback
from collections import Counter, deque
from contextlib import contextmanager
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Header

from ..core.io import messages
from .qos import latched_qos

FRAME_DONE_TOPIC = '/perimeter/frame_done'
FRAME_DONE_HISTORY = 100
WARN_PERIOD_S = 10.0


class FrameRejected(Exception):
    """A frame that a node cannot process: `key` counts the cause in diagnostics."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


class GraphNode(Node):
    """Base of the four nodes. Subclasses declare parameters through `param()`."""

    def __init__(self, name: str, **kwargs: Any):
        super().__init__(name, **kwargs)
        self._validators: dict[str, Callable[[Any], str | None]] = {}
        self.counters: Counter = Counter()
        self._last_warn: dict[str, float] = {}
        self._timings: dict[str, deque] = {}
        # transient_local: a flow controller whose reader matches late still gets the first acks
        self._frame_done_pub = self.create_publisher(Header, FRAME_DONE_TOPIC, latched_qos(FRAME_DONE_HISTORY))
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.status_message = 'ok'
        self.diagnostic_values: dict[str, str] = {}  # extra key/values of /diagnostics (e.g. the model in use)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        period = float(self.param('diagnostics_period_s', 1.0, 'period of /diagnostics messages (s)', (0.1, 60.0)))
        self.create_timer(period, self.publish_diagnostics)

    # ---------------------------------------------------------------- parameters
    def param(self, name: str, default: Any, description: str, value_range: tuple | None = None,
              choices: tuple | None = None) -> Any:
        """Declare a parameter with a descriptor (description, range) and return its value.

        A parameter already declared (shared by two parts of a node) returns its current value."""
        if self.has_parameter(name):
            return self.get_parameter(name).value
        desc = ParameterDescriptor(description=description)
        if value_range is not None:
            lo, hi = value_range
            if isinstance(default, bool) or not isinstance(default, (int, float)):
                raise TypeError(f'range given for non-numeric parameter {name}')
            if isinstance(default, int):
                desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            else:
                desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        if choices is not None:
            desc.additional_constraints = f'one of {list(choices)}'
            self._validators[name] = lambda v, c=choices, n=name: None if v in c else f'{n} must be one of {list(c)}, got {v!r}'
        value = self.declare_parameter(name, default, desc).value
        check = self._validators.get(name)
        if check is not None and check(value):
            raise ValueError(check(value))
        return value

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        for p in params:
            check = self._validators.get(p.name)
            reason = check(p.value) if check else None
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    # ---------------------------------------------------------------- problems and counts
    def warn(self, key: str, message: str) -> None:
        """Count the event `key` and log it at most once per WARN_PERIOD_S, with the count."""
        self.counters[key] += 1
        now = time.monotonic()
        if now - self._last_warn.get(key, -1e9) >= WARN_PERIOD_S:
            self._last_warn[key] = now
            self.get_logger().warning(f'{message} [{key}: {self.counters[key]} so far]')

    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[bytes], None], qos: Any):
        """A raw (serialized CDR) subscription whose callback can never take the node down: an
        unexpected exception is counted as `callback_error` and logged (rate-limited) with its trace."""
        def guarded(raw: bytes) -> None:
            try:
                callback(raw)
            except Exception as err:  # noqa: BLE001 -- one bad message must not kill the node
                self.warn('callback_error', f'error while handling a message on {topic}: {err!r}\n'
                                            f'{traceback.format_exc(limit=6)}')
        return self.create_subscription(msg_type, topic, guarded, qos, raw=True)

    @contextmanager
    def timed(self, stage: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.record_timing(stage, 1e3 * (time.perf_counter() - start))

    def record_timing(self, stage: str, ms: float) -> None:
        self._timings.setdefault(stage, deque(maxlen=200)).append(float(ms))

    def timing_medians_ms(self) -> dict[str, float]:
        return {k: float(np.median(v)) for k, v in self._timings.items() if v}

    def handle_frames(self, matched: list, dropped: list, process: Callable[[Any], None]) -> None:
        """Report the frames a StampMatcher dropped, then `process` each matched one; a
        FrameRejected from `process` drops that frame with its counted cause."""
        for d in dropped:
            self.drop(d.stamp_ns, 'frame_unmatched', f'frame at {d.stamp_ns} ns dropped: {d.reason}')
        for m in matched:
            try:
                process(m)
            except FrameRejected as rejected:
                self.drop(m.stamp_ns, rejected.key, f'frame at {m.stamp_ns} ns dropped: {rejected}')

    def drop(self, stamp_ns: int, key: str, message: str) -> None:
        self.warn(key, message)
        self.frame_done(stamp_ns, 'dropped')

    def frame_done(self, stamp_ns: int, status: str) -> None:
        """Tell the flow controller (replay) that this node finished with or dropped a frame."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        h = Header()
        h.stamp.sec, h.stamp.nanosec = sec, nanosec
        h.frame_id = f'{self.get_name()}:{status}'
        self._frame_done_pub.publish(h)

    def publish_diagnostics(self) -> None:
        values = dict(self.diagnostic_values)
        values.update({f'{k}_ms_median': f'{v:.2f}' for k, v in self.timing_medians_ms().items()})
        values.update({f'count_{k}': v for k, v in sorted(self.counters.items())})
        level = 0 if self.status_message == 'ok' else 1
        msg = messages.diagnostic_array(self.get_clock().now().nanoseconds, self.get_name(), level,
                                        self.status_message, values)
        self._diag_pub.publish(messages.serialize(msg))


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Standard main(): init, spin, clean shutdown on Ctrl-C or external shutdown."""
    import os
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    rclpy.init(args=args)
    node = None
    try:
        node = node_factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0
