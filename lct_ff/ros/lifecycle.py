"""Managed (lifecycle) lct_ff nodes: the hardware-facing ones come up in steps.

:class:`ManagedNode` is an :class:`~lct_ff.ros.node.LctNode` with the ROS 2 node lifecycle
(``rclpy.lifecycle``: the ``~/change_state``, ``~/get_state``, ... services and
``~/transition_event``, so ``ros2 lifecycle`` and launch_ros drive it). What each state means
for an lct_ff node:

- **unconfigured**: parameters declared and checked, publishers and subscriptions made (the
  graph can form), nothing opened, nothing published but ``/diagnostics``;
- **configuring** (:meth:`ManagedNode.configure_node`): open and check the device (the serial
  port, the hexapod controller). A device that is absent fails the transition: the node stays
  unconfigured, logs one ERROR line saying why, and ``/diagnostics`` reports it (ERROR);
- **inactive**: the device open, no output to hardware and no data published;
- **activating** (:meth:`ManagedNode.activate_node`): start publishing / commanding;
- **deactivating** (:meth:`ManagedNode.deactivate_node`): stop publishing; the commander parks
  the mirror at ``park_angle_deg`` first; the device stays open;
- **cleaning up** / **shutting down** (:meth:`ManagedNode.cleanup_node`): close the device.

``autostart`` (read-only parameter, default true): the node configures and activates itself at
start-up, so ``ros2 run lct_ff gyro_driver`` is one step as before; a configure that fails
then is retried every :data:`AUTOSTART_RETRY_S` (a device plugged in later is picked up, as the
serial link's reconnection did before) until it succeeds or a transition is requested from
outside. ``lct-ff bench`` and ``launch/bench.launch.py`` start the nodes with ``autostart``
false and bring them up through ``configure`` and ``activate`` themselves.

Each ``/diagnostics`` status of a managed node carries ``lifecycle_state``; while the node is not
active its level and message say so (unconfigured: WARN, or ERROR with the reason after a failed
configure; inactive: WARN).

Transitions run in the executor (a service request) or at start-up. The commander changes
its state under the process's callback lock (:data:`lct_ff.ros.inprocess.CALLBACK_LOCK`: a
command in flight on a ticker thread of a composed process); a source stops (joins) its
ticker thread before it touches the backend. An exception in a transition callback fails the
transition with an ERROR log instead of rclpy's silent ``ERROR`` return.
"""
from __future__ import annotations

import os
import traceback

from lifecycle_msgs.msg import State
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn

from lct_ff.errors import LctFfError
from lct_ff.ros.diagnostics import ERROR, WARN
from lct_ff.ros.node import LctNode
from lct_ff.ros.params import Param
from lct_ff.ros.sources import EpochSource

#: seconds between configure attempts under ``autostart`` after a failed one
AUTOSTART_RETRY_S = 2.0

#: the parameter every managed node declares
LIFECYCLE_PARAMS = [
    Param('autostart', True, 'Configure and activate at start-up (one step, as ros2 run '
          'users expect); false: wait in unconfigured for the lifecycle transitions '
          '(ros2 lifecycle set, launch, lct-ff bench).', read_only=True),
]

_LABELS = {State.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
           State.PRIMARY_STATE_INACTIVE: 'inactive', State.PRIMARY_STATE_ACTIVE: 'active',
           State.PRIMARY_STATE_FINALIZED: 'finalized'}


class ManagedNode(LifecycleNodeMixin, LctNode):
    """An :class:`LctNode` with the ROS 2 lifecycle (module docstring).

    Subclasses override :meth:`configure_node` (raise :class:`LctFfError` with the reason when
    the device is absent), :meth:`activate_node`, :meth:`deactivate_node` and
    :meth:`cleanup_node`, declare :data:`LIFECYCLE_PARAMS` with their own parameters, wrap
    their status function with :meth:`lifecycle_status`, and call :meth:`start_lifecycle` at
    the end of their constructor.
    """

    def __init__(self, **kwargs):
        LctNode.__init__(self, **kwargs)
        LifecycleNodeMixin.__init__(self)
        #: why the last configure failed ('' if it did not)
        self.configure_error = ''
        self._retry_timer = None

    # ------------------------------------------------------------------ what a node overrides
    def configure_node(self) -> None:
        """Open and check the device; raise :class:`LctFfError` naming what is missing."""

    def activate_node(self) -> None:
        """Start publishing / commanding."""

    def deactivate_node(self) -> None:
        """Stop publishing / commanding (the device stays open)."""

    def cleanup_node(self) -> None:
        """Close the device (back to unconfigured, or before shutdown)."""

    # ------------------------------------------------------------------ state
    @property
    def lifecycle_state(self) -> str:
        """``'unconfigured'``, ``'inactive'``, ``'active'``, ``'finalized'`` or a transition
        state's label (``'configuring'``, ...)."""
        state_id, label = self._state_machine.current_state
        return _LABELS.get(state_id, label)

    @property
    def is_active(self) -> bool:
        return self._state_machine.current_state[0] == State.PRIMARY_STATE_ACTIVE

    def start_lifecycle(self) -> None:
        """End of the constructor: with ``autostart``, configure and activate now."""
        if not self.get_parameter('autostart').value:
            self.get_logger().info('autostart false: unconfigured, waiting for the lifecycle '
                                   'transitions (configure, activate)')
            return
        self._autostart()

    def _autostart(self) -> None:
        if self._state_machine.current_state[0] != State.PRIMARY_STATE_UNCONFIGURED:
            self._stop_retry()                      # configured from outside meanwhile
            return
        if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
            self._stop_retry()
            self.trigger_activate()
        elif self._retry_timer is None:
            self._retry_timer = self.create_timer(AUTOSTART_RETRY_S, self._autostart)

    def _stop_retry(self) -> None:
        if self._retry_timer is not None:
            self.destroy_timer(self._retry_timer)
            self._retry_timer = None

    def lifecycle_status(self, status_fn):
        """``status_fn`` (the node's ``() -> (level, message, values)``) with the lifecycle
        state: ``lifecycle_state`` in the values; while not active, the level and message say
        why the node is quiet."""
        def status():
            level, message, values = status_fn()
            state = self.lifecycle_state
            values = dict(values, lifecycle_state=state)
            if state == 'unconfigured':
                if self.configure_error:
                    return ERROR, f'unconfigured: configure failed: {self.configure_error}', \
                        values
                return WARN, 'unconfigured: waiting for configure', values
            if state == 'inactive':
                return WARN, f'inactive: {self.inactive_text()}', values
            return level, message, values
        return status

    def inactive_text(self) -> str:
        """What the node does while inactive, for ``/diagnostics``."""
        return 'no output'

    # ------------------------------------------------------------------ rclpy's callbacks
    def _LifecycleNodeMixin__on_change_state(self, req, resp):  # noqa: N802 - rclpy's name
        """The ``~/change_state`` service: rclpy's, except that a transition the current state
        does not have (``ros2 lifecycle set /gyro_driver activate`` while unconfigured) is
        refused (``success`` false, one WARN line) instead of raising out of the executor,
        which ended the node process with a traceback. (rclpy looks this method up by its
        mangled name when it creates the service.)"""
        # lazy: rclpy is slow to import; only _LifecycleNodeMixin__on_change_state() needs it
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        try:
            return LifecycleNodeMixin._LifecycleNodeMixin__on_change_state(self, req, resp)
        except _rclpy.RCLError:
            what = req.transition.label or f'id {req.transition.id}'
            self.get_logger().warning(f'transition {what} refused: not a transition of the '
                                      f'{self.lifecycle_state} state')
            resp.success = False
            return resp

    def _transition(self, what: str, fn) -> TransitionCallbackReturn:
        try:
            fn()
        except LctFfError as exc:
            self.get_logger().error(f'{what} failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:  # noqa: BLE001 - rclpy would fail the transition silently
            tb = ''.join(traceback.format_exception(exc)).rstrip()
            self.get_logger().error(f'{what} failed:\n{tb}')
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state) -> TransitionCallbackReturn:
        def configure():
            try:
                self.configure_node()
            except Exception as exc:
                self.configure_error = str(exc) or type(exc).__name__
                # whatever was opened before the failure is closed again: unconfigured
                try:
                    self.cleanup_node()
                except Exception:  # noqa: BLE001 - the configure error is the one to report
                    pass
                raise
            self.configure_error = ''
        ret = self._transition('configure', configure)
        if ret == TransitionCallbackReturn.FAILURE:
            self.get_logger().error(
                'the node stays unconfigured'
                + (f' (autostart: retrying every {AUTOSTART_RETRY_S:g} s)'
                   if self.get_parameter('autostart').value else
                   f'; retry with: ros2 lifecycle set {self.get_fully_qualified_name()} '
                   'configure'), throttle_duration_sec=30.0)
        return ret

    def on_activate(self, state) -> TransitionCallbackReturn:
        # LifecycleNodeMixin's own on_activate activates its managed entities (lifecycle
        # publishers): this node has none; its output is gated by activate_node
        ret = self._transition('activate', self.activate_node)
        if ret == TransitionCallbackReturn.SUCCESS:
            self.get_logger().info('active')
        return ret

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        ret = self._transition('deactivate', self.deactivate_node)
        if ret == TransitionCallbackReturn.SUCCESS:
            self.get_logger().info(f'inactive: {self.inactive_text()}')
        return ret

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        return self._transition('cleanup', self.cleanup_node)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        def shutdown():
            if state.state_id == State.PRIMARY_STATE_ACTIVE:
                self.deactivate_node()
            if state.state_id in (State.PRIMARY_STATE_ACTIVE, State.PRIMARY_STATE_INACTIVE):
                self.cleanup_node()
        return self._transition('shutdown', shutdown)

    def on_error(self, state) -> TransitionCallbackReturn:
        # a transition raised past _transition (should not happen): close what is open and
        # go back to unconfigured
        return self._transition('error recovery', self.cleanup_node)

    def close(self) -> None:
        """Process exit (the runner): whatever the state, release the device."""
        self._stop_retry()
        self.cleanup_node()


def device_present(path: str, what: str) -> None:
    """Configure's check of a device file (a serial port): it exists and opens read-write.

    Raises :class:`LctFfError` naming ``what``, the path and the OS error. Opened
    non-blocking without becoming the controlling terminal, and closed at once: the port's
    owner (the link) opens it itself.
    """
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise LctFfError(f'{what} {path!r} is absent or cannot be opened '
                         f'({exc.strerror or exc})') from None
    os.close(fd)


class ManagedSource(EpochSource, ManagedNode):
    """A source node (:class:`~lct_ff.ros.sources.EpochSource`: ``gyro_driver``,
    ``adcs_source``) with the lifecycle.

    configure: the backend's device check (its factory's ``probe``, when it has one: the
    serial port is there, the hexapod controller answers); activate: the backend starts at
    the epoch (or waits for it, as before) and the ticker publishes; deactivate: the ticker
    stops, the backend (and its port) stays; a re-activated source publishes from then on
    (what the device delivered meanwhile is dropped, the simulated motion skips ahead);
    cleanup: the backend is closed. An epoch set while the source is not active is kept and
    used at activation.
    """

    def init_source(self) -> None:
        """In the constructor, after the parameters: the backend's own parameters declared
        (a bad one is a start-up error), then the lifecycle starts (``autostart``)."""
        self.backend = None
        self.timer = None
        self.epoch_ns = None
        declare = getattr(self.BACKENDS[self.params['backend']], 'declare', None)
        if declare is not None:
            declare(self)
        self.start_lifecycle()

    def configure_node(self) -> None:
        probe = getattr(self.BACKENDS[self.params['backend']], 'probe', None)
        if probe is not None:
            probe(self)

    def activate_node(self) -> None:
        if self.backend is None:
            self.init_epoch()
        else:
            if hasattr(self.backend, 'start_at'):
                self.backend.start_at(self.now_ns())
            self.start_ticker()

    def deactivate_node(self) -> None:
        self._stop_timer()

    def cleanup_node(self) -> None:
        EpochSource.close(self)
        self.backend = None
        self.epoch_ns = None

    def epoch_changed(self, changed: dict) -> None:
        if self.is_active:
            EpochSource.epoch_changed(self, changed)

    def inactive_text(self) -> str:
        return 'not publishing' + (' (backend open)' if self.backend is not None else '')

    def close(self) -> None:
        ManagedNode.close(self)
