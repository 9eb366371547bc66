"""Byte-level device I/O for the HIL bench (no ROS import).

- :mod:`.frames` — serial wire format v1 (COBS + CRC-16/CCITT-FALSE) to the terminal MCU
- :mod:`.clock_sync` — MCU clock → host time (offset and drift, online)
- :mod:`.terminal_link` — pyserial link to the MCU: gyro frames in, attitude / FSM frames out
- :mod:`.hexapod` — Newport XPS/HXP TCP ASCII client and pose → quaternion conversion
- :mod:`.emulators` — terminal (pty) and hexapod controller (TCP 127.0.0.1) emulators
- :mod:`.emulator_cli` — the command line of ``scripts/emulate_*.py`` (:func:`run_emulator`)
- :mod:`.backends` — the hardware backends the nodes plug in (registered with the nodes by
  :mod:`lct_ff.nodes.hardware_backends`)
- :mod:`.hil` — the emulator child process of the emulated HIL bench (``serve``)

Wire formats and how to connect the real bench: ``docs/hardware.md``.
"""
