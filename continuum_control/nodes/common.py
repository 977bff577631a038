"""The ROS side shared by every node: QoS, parameters from the table, main, stamps, input checks.

Everything here follows the two tables: :mod:`continuum_control.core.params` (parameters)
and :mod:`continuum_control.topics` (topic names, types and QoS kinds). A node author
typically writes::

    class PlantNode(Node):
        def __init__(self, **kwargs):
            super().__init__('plant', **kwargs)
            self.cfg = declare_table_params(self, params.PLANT, on_change=self._reconfigure)
            self.guard = BadInputGuard(self.get_logger())
            self.pub_tip = table_publisher(self, 'tip')
            self.sub_cmd = table_subscription(self, 'command', self._on_command)

        def _on_command(self, msg):
            dy = self.guard.array('command', msg.position, self.cfg.n_act, 'command.position [m]')
            if dy is None:
                return
            ...

    def main(args=None):
        run_node(PlantNode, args)

Stamps: step ``k`` has simulated time ``t_k = k / rate`` and is stamped with the integer
nanoseconds ``round(k * 1e9 / rate)`` (:func:`stamp_from_step`), everywhere.
"""
from __future__ import annotations

import contextlib
import importlib
import math
import signal
import sys
import threading
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from continuum_control import topics as topic_table
from continuum_control.core import params
from continuum_control.core.params import Config, ConfigError, Param
from continuum_control.wire import NS_PER_S, BadInput, step_ns  # the stamp rule, the error

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    'BadInput', 'BadInputGuard', 'NodeConfigError', 'UnknownTopicError',
    'declare_table_params', 'deferred_signals', 'descriptor_for', 'finite_array', 'finite_scalar',
    'message_class', 'qos_for', 'qos_for_topic', 'run_node', 'stamp_from_step',
    'stamp_to_ns', 'step_from_stamp', 'step_ns', 'table_publisher', 'table_subscription',
    'table_topic', 'config_values',
]


# --------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------

#: depth of each QoS kind (messages kept per topic): the topic table's
QOS_DEPTH = topic_table.QOS_DEPTH


class UnknownTopicError(KeyError):
    """A topic name that is not in :data:`continuum_control.topics.TOPICS`."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else 'unknown topic'


def qos_for(kind: str) -> QoSProfile:
    """The QoS profile of a topic-table QoS kind.

    - ``state``: reliable, volatile, keep last 100 (per-step data and commands);
    - ``latched``: reliable, transient local, keep last 1 (late joiners get the last one);
    - ``clock``: reliable, volatile, keep last 10.
    """
    if kind == topic_table.STATE:
        durability = DurabilityPolicy.VOLATILE
    elif kind == topic_table.LATCHED:
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    elif kind == topic_table.CLOCK:
        durability = DurabilityPolicy.VOLATILE
    else:
        raise ValueError(f'unknown QoS kind {kind!r}: expected one of '
                         f'{topic_table.STATE}, {topic_table.LATCHED}, {topic_table.CLOCK}')
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_DEPTH[kind],
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def table_topic(name: str) -> topic_table.Topic:
    """The table entry of a topic, by its table name (``tip``) or a resolved name (``/tip``,
    ``/ns/tip``: the longest table name that is a suffix of it); see ``topics.entry``."""
    t = topic_table.entry(name)
    if t is None:
        raise UnknownTopicError(f'topic {name!r} is not in the topic table '
                                f'(continuum_control/topics.py): known are '
                                f'{", ".join(t.name for t in topic_table.TOPICS)}')
    return t


def qos_for_topic(name: str) -> QoSProfile:
    """The QoS profile of a topic of the table (see :func:`table_topic` for the name)."""
    return qos_for(table_topic(name).qos)


def message_class(type_name: str) -> type:
    """The Python message class of a ROS type name ``pkg/msg/Type`` (or ``pkg/Type``)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'message type {type_name!r}: expected pkg/msg/Type')
    pkg, sub, cls = parts
    try:
        module = importlib.import_module(f'{pkg}.{sub}')
        return getattr(module, cls)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name!r} is not installed '
                         f'(no Python module {pkg}.{sub} with class {cls})') from None


def table_publisher(node: Node, name: str, **kwargs: Any):
    """A publisher on a table topic, with the table's type and QoS."""
    t = table_topic(name)
    return node.create_publisher(message_class(t.type), name, qos_for(t.qos), **kwargs)


def table_subscription(node: Node, name: str, callback: Callable, **kwargs: Any):
    """A subscription to a table topic, with the table's type and QoS (``raw=True`` passes
    serialized CDR bytes to ``callback``)."""
    t = table_topic(name)
    return node.create_subscription(message_class(t.type), name, callback, qos_for(t.qos),
                                    **kwargs)


# --------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------

class NodeConfigError(ConfigError):
    """A node's configuration breaks a rule of the table; the message says which.

    ``logged`` is true when the node already logged the message (``run_node`` then does not
    print it a second time).
    """

    def __init__(self, message: str, logged: bool = False):
        super().__init__(message)
        self.logged = logged


_ROS_TYPE = {
    'bool': ParameterType.PARAMETER_BOOL,
    'int': ParameterType.PARAMETER_INTEGER,
    'float': ParameterType.PARAMETER_DOUBLE,
    'str': ParameterType.PARAMETER_STRING,
    'float_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
}


def _unit_text(p: Param) -> str:
    if p.kind in ('str', 'bool'):
        return ''
    return f' [{p.unit}]' if p.unit else ' [dimensionless]'


def descriptor_for(p: Param, read_only: bool | None = None) -> ParameterDescriptor:
    """The ROS parameter descriptor of a table entry.

    The description ends with the unit in brackets; scalar numbers carry a
    ``FloatingPointRange``/``IntegerRange`` (inclusive, no step); arrays and strings state
    their rule in ``additional_constraints``. ``read_only`` overrides the table's flag.
    """
    d = ParameterDescriptor(
        name=p.name,
        type=_ROS_TYPE[p.kind],
        description=p.description + _unit_text(p),
        read_only=p.read_only if read_only is None else bool(read_only),
    )
    unit = f' {p.unit}' if p.unit else ''
    if p.kind == 'float' and p.low is not None and p.high is not None:
        d.floating_point_range = [FloatingPointRange(
            from_value=float(p.low), to_value=float(p.high), step=0.0)]
        d.additional_constraints = f'in [{p.low:g}, {p.high:g}]{unit}'
    elif p.kind == 'int' and p.low is not None and p.high is not None:
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=0)]
        d.additional_constraints = f'integer in [{int(p.low)}, {int(p.high)}]{unit}'
    elif p.kind == 'float_array':
        count = (f'{p.length} values' if p.length is not None
                 else 'one value per actuator (as many as tau0)')
        rng = (f', each in [{p.low:g}, {p.high:g}]{unit}'
               if p.low is not None and p.high is not None else '')
        d.additional_constraints = count + rng
    elif p.kind == 'str' and p.choices:
        d.additional_constraints = 'one of: ' + ', '.join(p.choices)
    return d


def _to_ros(p: Param, value: Any) -> Any:
    return list(value) if p.kind == 'float_array' else value


def _from_ros(p: Param, value: Any) -> Any:
    if p.kind == 'float_array' and value is not None and not isinstance(value, (str, bytes)):
        try:
            return tuple(float(v) for v in value)
        except TypeError:
            return value
    return value


def _ros_type_name(value: Any) -> str:
    try:
        return Parameter.Type.from_parameter_value(value).name
    except (TypeError, ValueError, AttributeError):
        return type(value).__name__


def _kind_hint(p: Param, value: Any) -> str:
    want = {'bool': 'a bool (true/false)', 'int': 'an integer', 'float': 'a float',
            'str': 'a string', 'float_array': 'a list of floats'}[p.kind]
    hint = ''
    if p.kind == 'float' and isinstance(value, int) and not isinstance(value, bool):
        hint = f' (write {float(value)!r})'
    elif p.kind == 'float_array':
        hint = ' (write every element with a decimal point, e.g. [1.0, 2.0, 3.0])'
    return (f'{p.name} = {value!r}: ROS type {_ros_type_name(value)}, expected {want}{hint} '
            f'({p.description})')


def _override_values(node: Node, table: Sequence[Param]) -> dict[str, Any]:
    """The values given to the node by --params-file / -p for the table's parameters."""
    overrides = getattr(node, '_parameter_overrides', None) or {}
    out = {}
    for p in table:
        par = overrides.get(p.name)
        if par is not None and getattr(par, 'value', None) is not None:
            out[p.name] = _from_ros(p, par.value)
    return out


def declare_table_params(node: Node, table_node: str | None, *,
                         on_change: Callable[[Config], None] | None = None,
                         read_only: bool | None = None) -> Config:
    """Declare the parameters of ``table_node`` (``None``: the whole table) on ``node``.

    Each parameter gets the table default and a descriptor (:func:`descriptor_for`); the
    values given at start (``--params-file``, ``-p``) win. The result goes through
    :func:`params.validate`: a broken rule is logged and raised as
    :class:`NodeConfigError` naming the value and the rule (``run_node`` turns it into
    exit code 2). Parameters that this node does not declare take the table default.

    Afterwards an on-set-parameters callback re-validates the whole configuration with each
    proposed change and refuses it (``SetParametersResult(successful=False, reason=...)``)
    when it breaks a rule. An accepted change updates the returned :class:`Config` in place
    and then calls ``on_change(cfg)``.

    ``read_only=True`` declares every parameter read-only (the recorder, which only records
    the configuration).
    """
    if table_node is None:
        table = params.TABLE
    elif table_node in params.NODES:
        table = params.node_params(table_node)
    else:
        raise ValueError(f'{table_node!r} is not a node of the parameter table '
                         f'({", ".join(params.NODES)})')
    declared = {p.name for p in table}
    log = node.get_logger()
    where = f'node {node.get_name()!r}'

    def fail(message: str) -> NodeConfigError:
        text = f'{where}: {message}'
        log.error(text)
        return NodeConfigError(text, logged=True)

    # 1. check what was given at start with the table's own messages (all problems at once)
    given = _override_values(node, table)
    if given:
        try:
            params.validate(given, only=declared)
        except ConfigError as e:
            raise fail(str(e)) from None

    # 2. declare, with the descriptors
    values: dict[str, Any] = {}
    errors: list[str] = []
    for p in table:
        try:
            par = node.declare_parameter(p.name, _to_ros(p, p.default),
                                         descriptor_for(p, read_only))
            values[p.name] = _from_ros(p, par.value)
        except InvalidParameterTypeException:
            errors.append(_kind_hint(p, given.get(p.name, '<given value>')))
        except InvalidParameterValueException as e:
            errors.append(f'{p.name}: {e}')
    if errors:
        raise fail('invalid configuration:\n  ' + '\n  '.join(errors))

    # 3. the rules over the declared values
    try:
        cfg = params.validate(values, only=declared)
    except ConfigError as e:
        raise fail(str(e)) from None

    by_name = {p.name: p for p in table}

    def proposed(changes: Sequence[Parameter]) -> dict[str, Any]:
        return {c.name: _from_ros(by_name[c.name], c.value)
                for c in changes if c.name in by_name}

    def on_set(changes: list[Parameter]) -> SetParametersResult:
        new = proposed(changes)
        if not new:
            return SetParametersResult(successful=True)
        current = {n: cfg[n] for n in declared}
        try:
            params.validate({**current, **new}, only=declared)
        except ConfigError as e:
            reason = str(e)
            log.warning(f'refused parameter change {new}: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def post_set(changes: list[Parameter]) -> None:
        new = proposed(changes)
        if not new:
            return
        current = {n: cfg[n] for n in declared}
        try:
            updated = params.validate({**current, **new}, only=declared)
        except ConfigError as e:  # cannot happen after on_set accepted; keep the old config
            log.error(f'parameter change {new} passed the check but not validate: {e}')
            return
        cfg.update(updated)
        log.info('parameters changed: ' + ', '.join(f'{k} = {v!r}' for k, v in new.items()))
        if on_change is not None:
            try:
                on_change(cfg)
            except Exception as e:  # a hook error must not break the parameter service
                log.error(f'on_change hook failed after {new}: {type(e).__name__}: {e}')

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)
    return cfg


# --------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------

@contextlib.contextmanager
def deferred_signals(signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)):
    """Hold SIGINT/SIGTERM back while the block runs (closing a bag, destroying a node):
    a second Ctrl-C then cannot cut it in the middle. Signals that arrived are noted in the
    yielded list and otherwise dropped (the program is stopping anyway). Outside the main
    thread this does nothing (Python only sets handlers there)."""
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return
    old = {}
    try:
        for sig in signals:
            old[sig] = signal.signal(sig, lambda signum, _frame: got.append(signum))
        yield got
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


def _hold_signals_for_exit() -> None:
    """From here on the program stops. rclpy hands the signal that stopped the node on to
    Python late (from its signal thread), so a KeyboardInterrupt could otherwise land in the
    middle of the clean-up or after it: ignore SIGINT/SIGTERM now, but exit at once on the
    third one (someone insisting on a hung clean-up)."""
    if threading.current_thread() is not threading.main_thread():
        return
    seen = [0]

    def handler(signum: int, _frame: Any) -> None:
        seen[0] += 1
        if seen[0] >= 3:
            raise SystemExit(128 + signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


class _Stopper:
    """Destroys the node and shuts rclpy down, once, whatever interrupts it."""

    def __init__(self) -> None:
        self.node: Node | None = None
        self.done = False

    def stop(self) -> None:
        if self.done:
            return
        _hold_signals_for_exit()
        node, self.node = self.node, None
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        self.done = True


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Jazzy-style main: init, create the node, spin until Ctrl-C / SIGTERM / shutdown.

    ``node_factory()`` builds the node (a Node subclass is fine). ``destroy_node()`` runs on
    every exit path (the recorder finalises its bag there), with SIGINT/SIGTERM held back
    from then on (a third one exits at once), then ``rclpy.try_shutdown()``. A signal that arrives while the node is still
    being built ends the program quietly too (the factory's rclpy calls fail on the
    shut-down context; a factory that holds resources should release them when its
    constructor raises). A :class:`ConfigError` from the factory prints its message to
    stderr (unless the node logged it already) and exits with code 2, without a traceback.
    """
    rclpy.init(args=args)
    stopper = _Stopper()
    code = 0
    try:
        try:
            stopper.node = node_factory()
            rclpy.spin(stopper.node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except ConfigError as e:
            if not getattr(e, 'logged', False):
                print(str(e), file=sys.stderr, flush=True)
            code = 2
        except Exception:
            # Ctrl-C / SIGTERM while the node was being built shuts the context down and
            # the next rclpy call fails: that is a shutdown, not a crash
            if rclpy.ok():
                raise
        finally:
            stopper.stop()
    except KeyboardInterrupt:  # the Python side of the first Ctrl-C, before the hold
        stopper.stop()
    if code:
        sys.exit(code)


# --------------------------------------------------------------------------------------
# stamps
# --------------------------------------------------------------------------------------

def stamp_from_step(k: int, rate: float) -> Time:
    """The stamp of step ``k`` (simulated time ``t_k = k / rate`` [s], ``rate`` in Hz)."""
    ns = step_ns(k, rate)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def stamp_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (or an int, returned as is)."""
    if isinstance(stamp, (int, np.integer)):
        return int(stamp)
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def step_from_stamp(stamp: Any, rate: float) -> int:
    """The step ``k`` whose stamp is ``stamp`` (inverse of :func:`stamp_from_step`)."""
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f'rate = {rate!r} Hz: must be a positive finite number')
    return int(round(stamp_to_ns(stamp) * float(rate) / 1e9))


# --------------------------------------------------------------------------------------
# checks on incoming data
# --------------------------------------------------------------------------------------

def finite_array(values: Any, n: int | None, what: str) -> np.ndarray:
    """``values`` as a float array of ``n`` finite elements (``n=None``: any length).

    Raises :class:`BadInput` naming ``what`` (e.g. ``'command.position [m]'``) otherwise.
    """
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise BadInput(f'{what}: not a list of numbers ({type(values).__name__})') from None
    if n is not None and arr.size != n:
        raise BadInput(f'{what}: {arr.size} values, expected {n}')
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = np.flatnonzero(bad)
        shown = ', '.join(f'[{i}] = {arr[i]}' for i in idx[:4])
        raise BadInput(f'{what}: non-finite value {shown}')
    return arr


def finite_scalar(value: Any, what: str) -> float:
    """``value`` as a finite float, or :class:`BadInput` naming ``what``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BadInput(f'{what}: not a number ({value!r})') from None
    if not math.isfinite(v):
        raise BadInput(f'{what}: non-finite value {v}')
    return v


class BadInputGuard:
    """Counts dropped messages per topic and warns at most once per ``period`` [s] per topic.

    The warning names the topic, the problem and how many were dropped since the last one.
    ``logger`` is an rclpy logger (or anything with ``.warning(str)``); ``clock`` returns
    seconds (monotonic by default).
    """

    def __init__(self, logger: Any, period: float = 5.0,
                 clock: Callable[[], float] = time.monotonic):
        if not period >= 0:
            raise ValueError(f'period = {period!r} s: must be >= 0')
        self.logger = logger
        self.period = float(period)
        self.clock = clock
        self.counts: dict[str, int] = {}
        self.last_reason: dict[str, str] = {}
        self._last_warn: dict[str, float] = {}
        self._since_warn: dict[str, int] = {}

    @property
    def total(self) -> int:
        """Messages dropped on every topic so far."""
        return sum(self.counts.values())

    def drop(self, topic: str, reason: str) -> None:
        """Record one dropped message on ``topic`` because of ``reason`` (throttled warning)."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._since_warn[topic] = self._since_warn.get(topic, 0) + 1
        self.last_reason[topic] = reason
        now = self.clock()
        last = self._last_warn.get(topic)
        if last is None or now - last >= self.period:
            n = self._since_warn[topic]
            more = f' ({n} dropped on this topic since the last warning)' if n > 1 else ''
            self.logger.warning(f'dropped a message on {topic}: {reason}{more}; '
                                f'{self.counts[topic]} dropped in total')
            self._last_warn[topic] = now
            self._since_warn[topic] = 0

    def parse(self, topic: str, parse: Callable[..., Any], *args: Any) -> Any | None:
        """``parse(*args)``, or ``None`` after recording a drop on ``topic`` when it raises
        :class:`BadInput`."""
        try:
            return parse(*args)
        except BadInput as e:
            self.drop(topic, str(e))
            return None

    def array(self, topic: str, values: Any, n: int | None, what: str) -> np.ndarray | None:
        """:func:`finite_array`, or ``None`` after recording a drop on ``topic``."""
        return self.parse(topic, finite_array, values, n, what)

    def scalar(self, topic: str, value: Any, what: str) -> float | None:
        """:func:`finite_scalar`, or ``None`` after recording a drop on ``topic``."""
        return self.parse(topic, finite_scalar, value, what)


def config_values(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """A plain ``{name: value}`` copy of a config (arrays as lists), e.g. for YAML."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}
