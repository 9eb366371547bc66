"""The ROS runtime the lct_ff nodes stand on (docs/architecture.md).

:mod:`.convert` (the only message <-> ndarray code), :mod:`.params` (declared parameters and
the params-file check), :mod:`.diagnostics`, :mod:`.runner` (start-up, placement, spin,
shutdown), :mod:`.inprocess` (the callback lock, direct delivery between composed nodes),
:mod:`.msgtext` and the node framework itself: topic names, QoS, input gates, the callback
guard, the node base class, sample clocks and the sources' epoch.
"""
