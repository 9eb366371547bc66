"""Thin rclpy nodes over :mod:`lct_ff.core` and :mod:`lct_ff.sim` (docs/nodes.md).

``adcs_source``, ``gyro_driver``, ``gyro_calibrator``, ``attitude_propagator`` and
``fsm_commander`` (one module each, ``main()`` = the console command / ``ros2 run``
executable), the source backends' registry (:mod:`.backend_registry`; the hardware ones from
:mod:`lct_ff.drivers` join it in :mod:`.hardware_backends`), :mod:`.probe` (a short-lived
node watching a running graph) and :mod:`.composed` (several nodes in one process). What the
nodes share (conversion, parameters, diagnostics, the runner, the node base class) is the
floor below, :mod:`lct_ff.ros`.
"""
