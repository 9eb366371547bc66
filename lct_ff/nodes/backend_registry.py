"""Where the source nodes find their backends: ``adcs_source`` and ``gyro_driver`` registries.

A backend is the seam between a source node and where its samples come from: an object with
``poll(now_ns) -> samples due at or before now_ns`` and ``close()``. ``sim`` is registered
here (:class:`lct_ff.sim.streams.SimAdcsBackend`, :class:`~lct_ff.sim.streams.SimGyroBackend`);
hardware backends (serial MCU, hexapod TCP) register under another name with
:func:`register_backend` (:mod:`lct_ff.nodes.hardware_backends`, loaded by
:func:`load_plugins`) and the nodes need no change. :func:`adcs_samples` and
:func:`gyro_samples` bring either kind's poll result into one form. No ROS import here.
"""
from __future__ import annotations

import importlib

import numpy as np

from lct_ff.sim.streams import NS_PER_S, SimAdcsBackend, SimGyroBackend

#: backend registries: name -> factory(node, params: dict, epoch_ns: int) -> backend. The
#: factory may declare further parameters on ``node`` (device path, baud rate, ...).
ADCS_BACKENDS: dict = {}
GYRO_BACKENDS: dict = {}
#: modules imported (when present) before a node looks a backend up; a driver module registers
#: its backends there with :func:`register_backend` (and FSM outputs with
#: :func:`lct_ff.nodes.fsm_commander.register_output`)
PLUGIN_MODULES = ('lct_ff.nodes.hardware_backends',)


def register_backend(kind: str, name: str, factory) -> None:
    """Register ``factory(node, params, epoch_ns)`` as backend ``name`` of 'adcs' / 'gyro'."""
    {'adcs': ADCS_BACKENDS, 'gyro': GYRO_BACKENDS}[kind][name] = factory


def load_plugins() -> None:
    """Import the driver modules that register hardware backends (missing ones are skipped)."""
    for name in PLUGIN_MODULES:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise


def adcs_samples(polled) -> tuple[list, list]:
    """An ADCS backend's poll result as ``(truth, adcs)`` lists of ``(t_ns, q)``.

    Accepts the sim form (that pair already) or a list of readings with ``t_s``, ``q`` and
    ``is_adcs`` (hardware backends: every reading is truth, ``is_adcs`` ones also ADCS).
    """
    if isinstance(polled, tuple):
        return polled
    truth, adcs = [], []
    for r in polled:
        s = (round(r.t_s * NS_PER_S), np.asarray(r.q, float))
        truth.append(s)
        if r.is_adcs:
            adcs.append(s)
    return truth, adcs


def gyro_samples(polled) -> list:
    """A gyro backend's poll result as ``[(t_ns, omega_sensor_rad_s, temperature_c), ...]``.

    Accepts those tuples or readings with ``t_s``, ``omega_sensor_rad_s``, ``temperature_c``.
    """
    out = []
    for r in polled:
        if isinstance(r, tuple):
            out.append(r)
        else:
            out.append((round(r.t_s * NS_PER_S), np.asarray(r.omega_sensor_rad_s, float),
                        getattr(r, 'temperature_c', None)))
    return out


ADCS_BACKENDS['sim'] = lambda node, params, epoch_ns: SimAdcsBackend(params, epoch_ns)
GYRO_BACKENDS['sim'] = lambda node, params, epoch_ns: SimGyroBackend(params, epoch_ns)
