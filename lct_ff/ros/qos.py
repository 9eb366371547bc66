"""The QoS profiles of the lct_ff topics, and why each is what it is.

Topic names (:class:`lct_ff.ros.topics.Topics`) are relative to the node's namespace;
below they are shown as they resolve in the root namespace.

QoS (why)
---------
- Sensor and estimate streams (``/gyro/*``, ``/lct/attitude``, ``/fsm/*``, ``/truth/attitude``)
  are RELIABLE, KEEP_LAST with a depth of :data:`STREAM_DEPTH` samples, VOLATILE: the bench
  requires that no sample is lost between nodes, and a queue of two seconds at 1 kHz absorbs a
  stalled subscriber without unbounded memory. A best-effort subscriber can still connect
  (reliable publishers serve best-effort readers).
- The chain nodes *subscribe* to the control streams with short queues, so that no
  backlog of stale samples can build (a flood of bad messages, a stalled node):
  ``fsm_commander`` takes ``/lct/attitude`` with :data:`CONTROL_DEPTH` samples
  (:data:`CONTROL_QOS`: 0.5 s at 1 kHz; a command computed from a sample older than
  ``max_command_age_s`` never reaches the mirror, for which a stale sample is worse than a
  lost one); the estimators take ``/gyro/rate_raw`` and ``/gyro/rate`` with
  :data:`ESTIMATOR_DEPTH` (:data:`ESTIMATOR_QOS`), enough for the bursts a source
  publishes after a late tick (every gyro sample carries information the integration
  needs) but bounded. The publishers keep :data:`STREAM_DEPTH`, so other readers (the
  recorder, a monitor) still get every sample through their own deep queues. Reliable,
  so nothing is lost while a node keeps up; the reject path is cheap so that it does.
- ``/adcs/attitude`` is published RELIABLE, KEEP_LAST 10, TRANSIENT_LOCAL (:data:`ADCS_QOS`,
  1 Hz; losing an ADCS update costs a whole second of propagation): a restarted
  ``attitude_propagator`` takes the latest update from the publisher's history at once
  (:data:`BOOTSTRAP_ADCS_QOS`) instead of waiting up to a second for the next one. ``/gyro/rate``
  is published TRANSIENT_LOCAL too (:data:`HISTORY_STREAM_QOS`), so the restarted propagator can
  re-propagate from that update to now (docs/nodes.md, "Restarts"). The nodes subscribe both
  topics VOLATILE for the live data, which matches any publisher (a volatile one too: a bag
  recorded before, ``ros2 topic pub``).
- The nodes' own subscriptions to the 1 Hz and latched inputs are deep (:data:`ADCS_SUB_QOS`,
  :data:`TARGET_SUB_QOS`: :data:`LOW_RATE_SUB_DEPTH`): a flood of bad messages is queued and
  counted one by one instead of overwriting a short queue before the node sees it. This keeps
  the latest-value meaning: the node takes every message in order, so the newest valid one wins;
  a backlog of *valid* messages cannot build on a 1 Hz topic, and the reject path is cheap.
- ``/lct/target_attitude`` is RELIABLE, TRANSIENT_LOCAL, depth 1 (latched, :data:`LATCHED_QOS`):
  a commander that starts after the planner still receives the current target (the history a
  late joiner gets is the publisher's: one message, whatever the subscriber's depth).
- ``/diagnostics`` uses the ROS default (reliable, depth 10).
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: samples kept per stream topic: 2 s at the highest supported rate (1 kHz)
STREAM_DEPTH = 2000

STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: queue of the commander's subscription to ``/lct/attitude`` (0.5 s at 1 kHz): bounded, and a
#: command from a sample that waited too long is withheld from the mirror anyway
#: (``max_command_age_s``)
CONTROL_DEPTH = 500

#: queue of an estimator's subscription to the gyro stream (``/gyro/rate_raw``, ``/gyro/rate``)
ESTIMATOR_DEPTH = 500

ESTIMATOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=ESTIMATOR_DEPTH,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=CONTROL_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: publishers of ``/adcs/attitude`` and ``/gyro/bias``: 10 updates kept, for late joiners too
ADCS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: the publisher of ``/gyro/rate`` (the calibrator): a stream that keeps its history for late
#: joiners (a restarted propagator re-propagates from the last ADCS update with it)
HISTORY_STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: queue of a node's subscription to a 1 Hz or latched input (``/adcs/attitude``,
#: ``/lct/target_attitude``): a flood is counted message by message (module docstring)
LOW_RATE_SUB_DEPTH = 500
ADCS_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOW_RATE_SUB_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
TARGET_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOW_RATE_SUB_DEPTH,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: the restarted propagator's one-off look into the publishers' histories (docs/nodes.md,
#: "Restarts"): the latest ADCS updates (the histories of every publisher of the topic share
#: the reader's queue: a second publisher's ten must not push out the source's), and the gyro
#: samples since
BOOTSTRAP_ADCS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOW_RATE_SUB_DEPTH,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
BOOTSTRAP_GYRO_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
