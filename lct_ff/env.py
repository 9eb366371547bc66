"""Safe process environment for everything lct_ff starts (scripts, tests, nodes, CLI).

Call :func:`apply_safe_defaults` before ``rclpy`` is imported or initialised. Only variables
that are *unset* are filled in, so an operator's explicit settings always win:

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: Fast DDS otherwise announces discovery multicast
  on every interface; nothing started by this project may talk to the machine's network.
- ``ROS_LOG_DIR``: rclpy needs a writable log directory (or ``HOME``); default ``<checkout>/log``
  when running from a checkout, else a per-user temporary directory.
- ``AMENT_PREFIX_PATH``: ``ament_index_python`` finds the installed ``share/lct_ff`` through it;
  default the running interpreter's prefix (the virtual environment).
- ``FASTRTPS_DEFAULT_PROFILES_FILE``: one of the two shipped Fast DDS profiles (fast discovery
  announcements). A node of the control chain gets ``fastdds_profile.xml`` (user data on UDP, so
  a node restarted after a crash receives at once); a process that only observes (``observer``:
  the recorder, the Foxglove bridge, ``lct-ff`` itself, test probes) gets
  ``fastdds_profile_observer.xml`` (user data over shared memory, whose deep queue a starved
  reader needs so that nothing recorded or counted is lost). Either replaces the other, so a
  child process started from an observer's environment gets its own; an operator's own file
  wins over both.
- ``ROS_DOMAIN_ID``: only when a domain id is passed (tests pick a distinct one per run).
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import sys
import tempfile
import time

from lct_ff.errors import LctFfError

PACKAGE_DIR = Path(__file__).resolve().parent
#: the checkout root when running from a source tree, else None
CHECKOUT_DIR = PACKAGE_DIR.parent if (PACKAGE_DIR.parent / 'package.xml').is_file() else None

_FASTDDS_PROFILE_NAME = 'fastdds_profile.xml'
_FASTDDS_OBSERVER_PROFILE_NAME = 'fastdds_profile_observer.xml'


def fastdds_profile_path(observer: bool = False) -> Path:
    """Path of a shipped Fast DDS profile (package data, present in source and install): the
    control chain's, or with ``observer`` the one for processes that only observe."""
    return PACKAGE_DIR / 'data' / (_FASTDDS_OBSERVER_PROFILE_NAME if observer
                                   else _FASTDDS_PROFILE_NAME)


def default_log_dir() -> Path:
    """``<checkout>/log/ros`` in a source tree, else ``$TMPDIR/lct_ff-<uid>/ros``."""
    if CHECKOUT_DIR is not None and os.access(CHECKOUT_DIR, os.W_OK):
        return CHECKOUT_DIR / 'log' / 'ros'
    return Path(tempfile.gettempdir()) / f'lct_ff-{os.getuid()}' / 'ros'


def apply_safe_defaults(environ: dict | None = None, *, domain_id: int | None = None,
                        observer: bool = False) -> dict:
    """Fill in safe ROS 2 environment defaults where unset; return the mapping.

    Parameters
    ----------
    environ : mutable mapping, optional
        The environment to update; ``os.environ`` by default (pass a copy to prepare the
        environment of a child process).
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` to set when unset (0..101, the range Fast DDS maps to valid ports).
    observer : bool
        The process only observes the graph (records, monitors, bridges): the observer
        profile (user data over shared memory) instead of the control chain's. A shipped
        profile already set is replaced by the one asked for; any other file is kept.
    """
    env = os.environ if environ is None else environ
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_LOG_DIR' not in env:
        log_dir = default_log_dir()
        log_dir.mkdir(parents=True, exist_ok=True)
        env['ROS_LOG_DIR'] = str(log_dir)
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    profile = fastdds_profile_path(observer)
    shipped = {str(fastdds_profile_path(False)), str(fastdds_profile_path(True))}
    if profile.is_file() and env.get('FASTRTPS_DEFAULT_PROFILES_FILE', str(profile)) in shipped:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    if domain_id is not None:
        if not 0 <= int(domain_id) <= 101:
            raise LctFfError(f'ROS_DOMAIN_ID {domain_id!r} is outside 0..101')
        env.setdefault('ROS_DOMAIN_ID', str(int(domain_id)))
    return env


def domain_id_for_run(seed: int | None = None) -> int:
    """A domain id in 10..99 derived from the process id, distinct between concurrent runs."""
    base = os.getpid() if seed is None else int(seed)
    return 10 + base % 90


def progress_bar(iterable=None, *, stream=None, **kwargs):
    """A tqdm progress bar on stderr only when stderr is a terminal.

    Redirected to a file or a CI log, tqdm's ``\\r`` frames would pile up as garbage lines;
    there the bar is disabled (the work and its result are unchanged). ``disable=True`` in
    ``kwargs`` always wins.
    """
    # lazy: tqdm is slow to import; only progress_bar() needs it
    from tqdm import tqdm
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, 'isatty', None)
    on_terminal = bool(isatty and isatty())
    kwargs['disable'] = bool(kwargs.get('disable')) or not on_terminal
    return tqdm(iterable, file=stream, **kwargs)


#: set by a parent that starts child processes (``lct-ff bench``: the nodes, the emulators):
#: the parent's pid
PARENT_PID_ENV = 'LCT_FF_PARENT_PID'


def die_with_parent() -> None:
    """Have the kernel send this process SIGTERM when the parent named in
    ``LCT_FF_PARENT_PID`` dies (Linux ``PR_SET_PDEATHSIG``).

    A bench killed hard (SIGKILL, an OOM kill, a test's timeout) would otherwise leave its
    nodes running, publishing on the same topics and domain (the next graph there would take
    their samples as its own), and its emulators serving their pseudo-terminal and TCP port.
    SIGTERM is the orderly stop (rclpy's handler, the emulators' own). If the parent is
    already gone when this runs, the process ends at once. Elsewhere than Linux: nothing.
    """
    want = os.environ.get(PARENT_PID_ENV, '')
    if not want.isdigit():
        return
    try:
        # lazy: ctypes takes ~5 ms to import; only die_with_parent() needs it
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != int(want):           # the parent died before the request took effect
        os.kill(os.getpid(), signal.SIGTERM)


def process_age_s() -> float | None:
    """Seconds since the kernel started this process (Linux ``/proc``; None elsewhere)."""
    try:
        with open('/proc/self/stat') as f:
            start_ticks = int(f.read().rsplit(')', 1)[1].split()[19])
        return time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError, IndexError, AttributeError):
        return None
