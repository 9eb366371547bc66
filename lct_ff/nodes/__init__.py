"""Thin rclpy nodes over :mod:`lct_ff.core` and :mod:`lct_ff.sim` (docs/nodes.md).

``adcs_source``, ``gyro_driver``, ``gyro_calibrator``, ``attitude_propagator`` and
``fsm_commander`` (one module each, ``main()`` = the console command / ``ros2 run``
executable), the shared helpers (:mod:`.convert` — the only message <-> ndarray code,
:mod:`.params`, :mod:`.diagnostics`, :mod:`.runner`, :mod:`.base`), the source backends'
registry (:mod:`.backend_registry`; the hardware ones from :mod:`lct_ff.drivers` join it in
:mod:`.hardware_backends`) and :mod:`.composed` (several nodes in one process).
"""
