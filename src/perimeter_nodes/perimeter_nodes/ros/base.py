"""What every node of the graph shares: the lifecycle, declared parameters, QoS overridable from
the params file, rate-limited warnings with counts, per-stage timing, the frame-done topic used
for flow control, and /diagnostics.

Lifecycle (rclpy LifecycleNode, services `/<node>/change_state`, `/<node>/get_state`, ...), as in
ros2/demos' lifecycle talker: a subclass declares its parameters in `__init__` and makes its
resources in `configure_resources()`: its stage objects and every publisher, subscription, timer
and service it creates there, which the base destroys on cleanup, shutdown and error recovery
(after `release_resources()`). Publishers made there are lifecycle publishers: they publish only
while the node is active. Subscriptions made with `subscribe()` process messages only while the
node is active; inactive, they drop and count them (`inactive_dropped`). The lifecycle services,
/diagnostics and the frame-done publisher belong to the node itself and live as long as it. With
the parameter `autostart` (default true) a node configures and activates itself as soon as it is
constructed, so stand-alone use, replay and tests see an active node; `perimeter launch` starts
the nodes with `autostart:=false` and brings them up in pipeline order."""
from __future__ import annotations

import dataclasses
import time
import traceback
from collections import Counter, deque
from contextlib import contextmanager
from enum import StrEnum
from functools import partial
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.lifecycle.publisher import LifecyclePublisher
from rclpy.node import Node
from rclpy.qos_overriding_options import InvalidQosOverridesError
from std_msgs.msg import Header

from ..core.config import settings
from ..core.errors import PerimeterError
from ..core.io import messages
from . import DDS_PROFILE
from .qos import latched_qos, overridable

FRAME_DONE_TOPIC = '/perimeter/frame_done'
FRAME_DONE_HISTORY = 100
# tsdf_fuser's latched std_msgs/Bool: whether the fusion has use for stereo depth now (WallFusion.needs_stereo)
STEREO_WANTED_TOPIC = '/perimeter/stereo_wanted'
READ_ONLY_NOTE = ' [read-only at runtime: set it in the params file]'     # ends a read-only parameter's description


class FrameStatus(StrEnum):
    """What a node reports of a frame on /perimeter/frame_done (header.frame_id `node:status`).

    Every status but DEPTH_DONE ends the frame for flow control; the estimator's (PUBLISHED ...
    FAILED) answer a wall cloud, not a frame."""

    FUSED = 'fused'                 # tsdf_fuser fused it (TSDF or floor scan)
    SKIPPED = 'skipped'             # tsdf_fuser: a floor scan kept for later (floor height unknown)
    DROPPED = 'dropped'             # a node could not use it (the cause is counted in /diagnostics)
    SKIPPED_BUSY = 'skipped_busy'   # mvs_depth left it out while the graph was busy with earlier frames
    # mvs_depth's stereo of an RGB-only frame is done (depth published, or none): not the frame's
    # end, which tsdf_fuser reports; a replay with flow control waits for both, so that stereo
    # sees every frame it would see live at any pace.
    DEPTH_DONE = 'depth_done'
    PUBLISHED = 'published'
    UNCHANGED = 'unchanged'
    SUPERSEDED = 'superseded'
    CLEARED = 'cleared'
    FAILED = 'failed'


def parse_frame_done(raw: bytes) -> tuple[str, str, int]:
    """(node, status, stamp_ns) of a /perimeter/frame_done message."""
    h = messages.deserialize(raw, messages.HEADER)
    node, _, status = h.frame_id.partition(':')
    return node, status, messages.stamp_to_ns(h.stamp)


def frame_end(raw: bytes) -> int | None:
    """The stamp of the frame a /perimeter/frame_done message ends, or None: DEPTH_DONE and the
    estimator's reports are not a frame's end."""
    node, status, stamp_ns = parse_frame_done(raw)
    if status == FrameStatus.DEPTH_DONE or node == 'perimeter_estimator':
        return None
    return stamp_ns


WARN_PERIOD_S = 10.0


class FrameRejected(Exception):
    """A frame that a node cannot process: `key` counts the cause in diagnostics."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


class _StartsItself(type(LifecycleNode)):
    """Metaclass of GraphNode: once the whole constructor chain has run (the subclass's publishers
    and subscriptions exist), a node whose `autostart` parameter is true configures and activates
    itself."""

    def __call__(cls, *args: Any, **kwargs: Any):
        node = super().__call__(*args, **kwargs)
        node._autostart()
        return node


RCLError = _rclpy.RCLError
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class GraphNode(LifecycleNode, metaclass=_StartsItself):
    """Base of the four nodes. Subclasses declare parameters through `param()`."""

    _qos_overridable = False  # rclpy's own publishers (parameter events), made in Node.__init__, are not
    _configuring = False      # entities created meanwhile belong to the configured state (see _own)

    def __init__(self, name: str, **kwargs: Any):
        super().__init__(name, **kwargs)
        self._service_change_state.callback = partial(self._refuse_invalid_transitions,
                                                      self._service_change_state.callback)
        self._qos_overridable = True
        self._owned: list[tuple[Any, Callable[[Any], Any]]] = []    # (entity, its destroy method)
        self._active = False
        self._destroyed = False  # set by destroy_node: callbacks still in flight publish nothing more
        self.transition_error: str | None = None  # why the last lifecycle transition failed
        self._validators: dict[str, Callable[[Any], str | None]] = {}
        self.declared_defaults: dict[str, Any] = {}     # parameter -> its default, in declaration order
        self._on_change: dict[str, Callable[[Any], None]] = {}
        self.counters: Counter = Counter()
        self._last_warn: dict[str, float] = {}
        self._timings: dict[str, deque] = {}
        # transient_local: a flow controller whose reader matches late still gets the first acks
        self._frame_done_pub = self.create_publisher(Header, FRAME_DONE_TOPIC, latched_qos(FRAME_DONE_HISTORY))
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.status_message = 'ok'
        self.faults: dict[str, str] = {}    # what is failing now (e.g. autosave): /diagnostics ERROR with the cause
        self.diagnostic_values: dict[str, str] = {}  # extra key/values of /diagnostics (e.g. the model in use)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._parameters_set)
        period = float(self.param('diagnostics_period_s', 1.0, 'period of /diagnostics messages (s)', (0.1, 60.0)))
        self.create_timer(period, self.publish_diagnostics)
        self.autostart = bool(self.param('autostart', True, 'configure and activate at start (false: stay '
                                         'unconfigured until a lifecycle manager such as `perimeter launch` '
                                         'brings the node up)'))

    def destroy_node(self) -> None:
        """Destroy the node; a callback still running in another thread stops publishing (its
        publishers' handles are gone) instead of failing with rclpy's InvalidHandle."""
        self._destroyed = True
        self._active = False
        super().destroy_node()

    # ---------------------------------------------------------------- lifecycle
    def configure_resources(self) -> None:
        """Hook of the configure transition (load models, allocate state). An exception fails the
        transition: the node stays unconfigured, with the reason in its log and diagnostics."""

    def release_resources(self) -> None:
        """Hook of the cleanup and shutdown transitions: undo `configure_resources`."""

    @property
    def lifecycle_state(self) -> str:
        """'unconfigured', 'inactive', 'active', 'finalized' (or a transition state)."""
        return self._state_machine.current_state[1]

    @property
    def is_active(self) -> bool:
        return self._active

    def _hook(self, transition: str, hook: Callable[[], None]) -> TransitionCallbackReturn:
        self.transition_error = None
        try:
            hook()
        except Exception as err:  # noqa: BLE001 -- a failed transition is reported, the node lives on
            self.transition_error = f'{transition} failed: {err}'
            self.get_logger().error(f'{self.transition_error}\n{traceback.format_exc(limit=6)}')
            return FAILURE
        return SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._configuring = True
        try:
            result = self._hook('configure', self.configure_resources)
        finally:
            self._configuring = False
        if result != SUCCESS:
            self._destroy_owned()       # what a failed configure made before it failed
            return result
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)     # enables the lifecycle publishers
        self._active = result == SUCCESS
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = self._release('cleanup')
        return super().on_cleanup(state) if result == SUCCESS else result

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        if state.label in ('inactive', 'active'):
            self._release('shutdown')
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._release('error recovery')
        return super().on_error(state)  # SUCCESS: back to unconfigured

    def _release(self, transition: str) -> TransitionCallbackReturn:
        """release_resources(), then destroy what configure made."""
        result = self._hook(transition, self.release_resources)
        self._destroy_owned()
        return result

    def _destroy_owned(self) -> None:
        while self._owned:
            entity, destroy = self._owned.pop()
            destroy(entity)

    def _own(self, entity: Any, destroy: Callable[[Any], Any]) -> Any:
        if self._configuring:
            self._owned.append((entity, destroy))
        return entity

    def _refuse_invalid_transitions(self, change_state: Callable, request: Any, response: Any) -> Any:
        """rclpy's change_state service raises on a transition the current state does not have,
        which stops the node's executor; answer success=False instead."""
        try:
            return change_state(request, response)
        except RCLError as err:
            t = request.transition
            self.warn('invalid_transition', f'lifecycle transition {t.label or t.id} refused in state '
                                            f'{self.lifecycle_state}: {err}')
            response.success = False
            return response

    def _autostart(self) -> None:
        if not self.autostart:
            return
        for transition, trigger in (('configure', self.trigger_configure), ('activate', self.trigger_activate)):
            if trigger() != SUCCESS:
                name, reason = self.get_name(), self.transition_error or f'{transition} failed'
                self.destroy_node()
                raise RuntimeError(f'{name} could not {transition} at start: {reason}')

    # ---------------------------------------------------------------- QoS overridable from the params file
    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, **kwargs: Any):
        """Node.create_publisher, with the QoS overridable through `qos_overrides.<topic>.publisher.*`;
        made while configuring: a lifecycle publisher (publishes only while active), destroyed on cleanup."""
        if not self._configuring:
            return self._overridable('publisher', topic, super().create_publisher, msg_type, topic, qos_profile,
                                     **kwargs)
        publisher = self._overridable('publisher', topic, super().create_publisher, msg_type, topic, qos_profile,
                                      publisher_class=LifecyclePublisher, **kwargs)
        self._managed_entities.add(publisher)
        return self._own(publisher, self.destroy_lifecycle_publisher)

    def create_subscription(self, msg_type: Any, topic: str, callback: Callable, qos_profile: Any, **kwargs: Any):
        """Node.create_subscription, with the QoS overridable through `qos_overrides.<topic>.subscription.*`."""
        return self._own(self._overridable('subscription', topic, super().create_subscription, msg_type, topic,
                                           callback, qos_profile, **kwargs), self.destroy_subscription)

    def create_timer(self, *args: Any, **kwargs: Any):
        return self._own(super().create_timer(*args, **kwargs), self.destroy_timer)

    def create_service(self, *args: Any, **kwargs: Any):
        return self._own(super().create_service(*args, **kwargs), self.destroy_service)

    def _overridable(self, kind: str, topic: str, create: Callable, *args: Any, **kwargs: Any):
        if self._qos_overridable:
            kwargs.setdefault('qos_overriding_options', overridable())
        try:
            return create(*args, **kwargs)
        except (InvalidQosOverridesError, InvalidParameterTypeException, RuntimeError) as err:
            if 'qos' not in str(err).lower():
                raise
            raise ValueError(f'{self.get_name()}: bad qos_overrides.{self.resolve_topic_name(topic)}.{kind} in the '
                             f'params file ({err}); reliability is reliable or best_effort, durability volatile '
                             f'or transient_local, history keep_last or keep_all, depth an integer') from err

    # ---------------------------------------------------------------- parameters
    def param(self, name: str, default: Any, description: str, value_range: tuple | None = None,
              choices: tuple | None = None, on_configure: bool = False,
              on_change: Callable[[Any], None] | None = None) -> Any:
        """Declare a parameter with a descriptor (description, range) and return its value.

        Parameters are read when the node is made and are read-only at runtime (a change would be
        accepted and ignored otherwise); on_configure: the node reads it again on each configure
        transition, so a runtime change takes effect at the next configure; on_change: a runtime
        change is handed to this callable (with the new value) and takes effect at once.
        A parameter already declared (shared by two parts of a node) returns its current value."""
        if self.has_parameter(name):
            return self.get_parameter(name).value
        if on_change is not None:
            self._on_change[name] = on_change
        elif not on_configure:
            description = f'{description}{READ_ONLY_NOTE}'
        desc = ParameterDescriptor(description=description, read_only=not (on_configure or on_change))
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
        try:
            value = self.declare_parameter(name, default, desc).value
        except InvalidParameterTypeException as err:
            raise ValueError(f'{self.get_name()}: parameter {name} ({description}) has the wrong type: {err}. '
                             f'Fix it in the params file (a float needs a decimal point, e.g. 1.0)') from err
        except InvalidParameterValueException as err:
            allowed = f'; allowed: [{value_range[0]}, {value_range[1]}]' if value_range is not None else ''
            raise ValueError(f'{self.get_name()}: parameter {name} ({description}) rejected: {err}{allowed}. '
                             'Fix it in the params file') from err
        check = self._validators.get(name)
        if check is not None and check(value):
            raise ValueError(check(value))
        self.declared_defaults[name] = default
        return value

    def declare_config(self, config_cls: type, on_change: dict[str, Callable[[Any], None]] | None = None) -> Any:
        """Declare a parameter for each setting of a config dataclass (core.config: name,
        description, range, choices; the default is the dataclass's) and return the config made of
        their values. A setting marked runtime is read again on each configure (`read_config`),
        or, named in on_change, handed to its callable at once; the others are read-only."""
        defaults, values = config_cls(), {}
        for f, s in settings(config_cls):
            name = s.name or f.name
            values[f.name] = self.param(name, getattr(defaults, f.name), s.description, s.value_range, s.choices,
                                        on_configure=s.runtime and name not in (on_change or {}),
                                        on_change=(on_change or {}).get(name))
        return self._config(config_cls, defaults, values)

    def read_config(self, config_cls: type, base: Any = None) -> Any:
        """`base` (the config's defaults when None) with every setting of config_cls at its parameter's
        current value (the settings must have been declared by `declare_config`)."""
        base = config_cls() if base is None else base
        values = {f.name: self.get_parameter(s.name or f.name).value for f, s in settings(config_cls)}
        return self._config(config_cls, base, values)

    def _config(self, config_cls: type, base: Any, values: dict) -> Any:
        try:
            return dataclasses.replace(base, **values)
        except PerimeterError as err:       # ConfigError / InputError of the config's own checks
            raise ValueError(f'{self.get_name()}: parameters rejected ({config_cls.__name__}): {err}. Fix them in '
                             'the params file') from err

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        for p in params:
            check = self._validators.get(p.name)
            reason = check(p.value) if check else None
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _parameters_set(self, params: list) -> None:
        for p in params:
            handler = self._on_change.get(p.name)
            if handler is not None:
                handler(p.value)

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
        unexpected exception is counted as `callback_error` and logged (rate-limited) with its trace.
        Messages arriving while the node is not active are dropped and counted (`inactive_dropped`)."""
        def guarded(raw: bytes) -> None:
            if self._destroyed:
                return
            if not self._active:
                self.warn('inactive_dropped', f'message on {topic} dropped: the node is {self.lifecycle_state}, '
                                              'not active')
                return
            try:
                callback(raw)
            except Exception as err:  # noqa: BLE001 -- one bad message must not kill the node
                if self._destroyed:  # destroyed mid-callback: its publishers are gone, nothing to report
                    return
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

    def handle_frames(self, matched: list, dropped: list, process: Callable[[Any], None],
                      drop_status: FrameStatus = FrameStatus.DROPPED) -> None:
        """Report the frames a StampMatcher dropped, then `process` each matched one; a
        FrameRejected from `process` drops that frame with its counted cause. drop_status: the
        frame_done status of a drop (FrameStatus.DEPTH_DONE where a drop here is not the frame's end)."""
        for d in dropped:
            self.drop(d.stamp_ns, 'frame_unmatched', f'frame at {d.stamp_ns} ns dropped: {d.reason}', drop_status)
        for m in matched:
            try:
                process(m)
            except FrameRejected as rejected:
                self.drop(m.stamp_ns, rejected.key, f'frame at {m.stamp_ns} ns dropped: {rejected}', drop_status)

    def drop(self, stamp_ns: int, key: str, message: str, status: FrameStatus = FrameStatus.DROPPED) -> None:
        self.warn(key, message)
        self.frame_done(stamp_ns, status)

    def frame_done(self, stamp_ns: int, status: FrameStatus) -> None:
        """Tell the flow controller (replay) that this node finished with or dropped a frame."""
        if self._destroyed:
            return
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        h = Header()
        h.stamp.sec, h.stamp.nanosec = sec, nanosec
        h.frame_id = f'{self.get_name()}:{status}'
        self._frame_done_pub.publish(h)

    def publish_diagnostics(self) -> None:
        if self._destroyed:
            return
        state = self.lifecycle_state
        values = {'lifecycle_state': state, 'dds_profile': DDS_PROFILE, **self.diagnostic_values}
        values.update({f'{k}_ms_median': f'{v:.2f}' for k, v in self.timing_medians_ms().items()})
        values.update({f'count_{k}': v for k, v in sorted(self.counters.items())})
        level, status = (0 if self.status_message == 'ok' else 1), self.status_message
        if self.faults:
            level, status = 2, '; '.join(self.faults.values())
        elif self.transition_error:
            level, status = 2, self.transition_error
        elif not self._active and status == 'ok':
            level, status = 1, f'{state}: not processing messages'
        msg = messages.diagnostic_array(self.get_clock().now().nanoseconds, self.get_name(), level, status, values)
        self._diag_pub.publish(messages.serialize(msg))


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Standard main(): init, spin, clean shutdown on Ctrl-C or external shutdown."""
    import os
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from .process import die_with_supervisor
    die_with_supervisor()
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
