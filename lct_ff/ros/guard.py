"""The callback guard of every lct_ff node.

:class:`lct_ff.ros.node.LctNode` wraps every subscription and timer callback in
:func:`guarded`: an unexpected exception (a bug, a numpy error, a driver fault) is counted,
logged and reported on ``/diagnostics`` instead of ending the process; the next message or tick
is handled normally.
"""
from __future__ import annotations

import functools
import inspect
import traceback

import rclpy
from rclpy.executors import ExternalShutdownException

from lct_ff.ros.diagnostics import CallbackErrors
from lct_ff.ros.inprocess import CALLBACK_LOCK

#: a callback that keeps raising is logged again at most this often (s, per node)
CALLBACK_ERROR_LOG_PERIOD_S = 5.0

#: argument counts rclpy calls a callback with, in the order it tries them
SUBSCRIPTION_NARGS = (1, 2)     # (msg) or (msg, MessageInfo), chosen by the signature
TIMER_NARGS = (0,)


def guarded(node, name: str, fn, nargs: tuple[int, ...] | None = None):
    """``fn`` wrapped so that an unexpected exception does not leave the executor.

    An ``Exception`` raised by ``fn`` is counted in ``node.callback_errors``
    (:class:`~lct_ff.ros.diagnostics.CallbackErrors`, under ``name``) and logged at ERROR,
    with the traceback the first time ``name`` raises and afterwards one line at most every
    :data:`CALLBACK_ERROR_LOG_PERIOD_S` per ``name``; the call then returns ``None``.
    Re-raised instead: ``BaseException`` (KeyboardInterrupt, SystemExit) and
    ``ExternalShutdownException``. Anything raised once the node's context is no longer ok
    (a publish that raced the shutdown: "publisher's context is invalid") is the ordinary
    stop, not a fault: it is dropped without a word. Re-raising it would not end anything
    sooner: the EventsExecutor catches what a callback raises and logs it as FATAL with a
    traceback, on every other Ctrl-C; the spin loop ends on the shut-down context anyway.

    The wrapper keeps ``fn``'s signature (``functools.wraps``: rclpy inspects it to decide
    whether a subscription callback gets the MessageInfo) and takes exactly the first count
    of ``nargs`` that signature accepts, so the success path is one call frame and a
    try block: no ``*args`` tuple, no clock read. The call holds
    :data:`lct_ff.ros.inprocess.CALLBACK_LOCK` (ticker threads and the executor never run
    callbacks of one process at once). Coroutine functions are returned unwrapped (the executor
    awaits them; no lct_ff node has one).
    """
    if inspect.iscoroutinefunction(fn):
        return fn

    def failed(exc: Exception) -> bool:
        return _callback_failed(node, name, exc)

    n = _accepted_nargs(fn, nargs or ())
    if n == 0:
        def call():
            try:
                with CALLBACK_LOCK:
                    return fn()
            except Exception as exc:
                if failed(exc):
                    raise
    elif n == 1:
        def call(a):
            try:
                with CALLBACK_LOCK:
                    return fn(a)
            except Exception as exc:
                if failed(exc):
                    raise
    elif n == 2:
        def call(a, b):
            try:
                with CALLBACK_LOCK:
                    return fn(a, b)
            except Exception as exc:
                if failed(exc):
                    raise
    else:
        def call(*args):
            try:
                with CALLBACK_LOCK:
                    return fn(*args)
            except Exception as exc:
                if failed(exc):
                    raise
    return functools.wraps(fn)(call)


def _accepted_nargs(fn, nargs) -> int | None:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    for n in nargs:
        try:
            sig.bind(*range(n))
            return n
        except TypeError:
            pass
    return None


def _callback_failed(node, name: str, exc: Exception) -> bool:
    """The guard's error path: True if ``exc`` must propagate, else counted and logged
    (or, raced with the shutdown, dropped: :func:`guarded`)."""
    if isinstance(exc, ExternalShutdownException):
        return True
    if not rclpy.ok(context=node.context):
        return False
    errors = getattr(node, 'callback_errors', None)
    if errors is None:
        errors = node.callback_errors = CallbackErrors()
    n = errors.record(name, exc)
    # throttled here, per callback name: rclpy's throttle_duration_sec would share one
    # period among all callbacks (it keys on the call site) and costs ~0.2 ms per suppressed
    # call (it inspects the caller's frame and source line even when it logs nothing)
    if not errors.log_due(name, CALLBACK_ERROR_LOG_PERIOD_S):
        return False
    if n == 1:
        tb = ''.join(traceback.format_exception(exc)).rstrip()
        node.get_logger().error(f'callback {name} raised, the node keeps running '
                                f'(counted on /diagnostics as callback_errors/{name}):\n{tb}')
    else:
        node.get_logger().error(f'callback {name} raised again ({n} times so far, logged at '
                                f'most every {CALLBACK_ERROR_LOG_PERIOD_S:g} s): {errors.last}')
    return False


def _callable_name(fn) -> str:
    return getattr(fn, '__qualname__', None) or type(fn).__name__
