"""``live_bridge``: the running graph over the Foxglove WebSocket protocol (``foxglove-sdk``).

Every topic the graph has (found by discovery, so namespaced graphs work as they are) is
advertised as a channel with its ``ros2msg`` schema (the same text rosbag2 and our bags store,
:func:`lct_ff.bag.msgdef.full_definition`) and ``cdr`` messages: the CDR bytes received from
DDS are forwarded untouched (``raw=True`` subscriptions), so Foxglove decodes exactly what the
graph published. A topic is subscribed on the ROS side only while a Foxglove client is
subscribed to its channel: an idle bridge puts no load on the graph.

For Foxglove's 3D panel the bridge adds two channels of Foxglove's own schemas
(protobuf, from the SDK):

- ``/foxglove/frames`` (``foxglove.FrameTransforms``): ``hexapod → lct_body`` (the estimate,
  ``/lct/attitude``), ``hexapod → lct_body_truth`` (``/truth/attitude`` when the graph has
  it), ``lct_body → fsm`` (fixed, the Eq 10 axis map) and ``fsm → fsm_beam`` (the beam the
  commanded mirror angles of ``/fsm/command`` produce); :mod:`lct_ff.core.frames` computes
  them, at most ``frames_rate_hz``. Each set is stamped with a command's stamp and carries the
  estimate of that stamp (the one the command was made from; the latest one if it was lost).
- ``/foxglove/scene`` (``foxglove.SceneUpdate``): the terminal as a box in ``lct_body`` and
  its beam as an arrow along ``+z`` of ``fsm_beam``, both frame-locked (sent once a second).
- ``/foxglove/pointing_error`` (JSON): the pointing error ``ε``, ``α`` (Eq 20-22,
  :func:`lct_ff.core.metrics.error_vectors`) of each ``/lct/attitude`` sample against the
  ``/truth/attitude`` sample of the same stamp, as the bench scores it (simulated benches
  publish the truth; without it the channel stays silent).

Foxglove's ``FrameTransforms`` were chosen over ``tf2_msgs/TFMessage`` because the SDK ships
them (no extra ROS package) and the 3D panel reads them natively; they exist only on the
WebSocket, never on the ROS graph.

Why this file is longer than 250 lines: the channel contents are built elsewhere
(:mod:`lct_ff.ros.foxglove_frames`: frames, scene, pointing error, subscription counting);
what stays is the node's own job, which has three parts that share its state: discovery of
the graph and advertising a channel per topic, raw subscriptions opened and closed as
Foxglove clients come and go (with QoS adapted to each topic's publishers), and the frame
inputs. Splitting them would pass the same dozen dictionaries between files.
"""
from __future__ import annotations

from collections import Counter
import sys
import threading
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from lct_ff.bag.msgdef import full_definition
from lct_ff.bag.qos import adapt_to_offers, qos_dict
from lct_ff.bag.select import TopicFilter
from lct_ff.core import frames
from lct_ff.errors import LctFfError
from lct_ff.nodes.recorder import import_message_type
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import OK, WARN, Diagnostics
from lct_ff.ros.foxglove_frames import (
    FRAMES_CHANNEL,
    PAIR_DEPTH,
    POINTING_CHANNEL,
    POINTING_SCHEMA,
    SCENE_CHANNEL,
    StampPairer,
    SubscriptionCounter,
    frame_transforms,
    load_fsm_config,
    pointing_record,
    scene_update,
)
from lct_ff.ros.node import LctNode
from lct_ff.ros.params import Param, ParameterSet, ParameterStartupError
from lct_ff.ros.runner import main_for

#: Foxglove's SDK server speaks this subprotocol only (a client must offer it)
SUBPROTOCOL = 'foxglove.sdk.v1'

PARAMS = [
    Param('host', '127.0.0.1', 'Address the WebSocket server binds to (0.0.0.0: every '
          'interface; the default keeps it on this machine).', read_only=True),
    Param('port', 8765, 'TCP port of the WebSocket server; 0 = any free port (logged).',
          min_value=0, max_value=65535, read_only=True),
    Param('include_regex', '', 'Regular expression (full match) of the topics served; empty '
          '= every topic.', read_only=True),
    Param('exclude_regex', '', 'Regular expression (full match) of topics never served.',
          read_only=True),
    Param('include_hidden', False, 'Also serve hidden topics (a name part starting with _).',
          read_only=True),
    Param('discovery_period_s', 0.5, 'How often the graph is searched for new and vanished '
          'topics (s).', min_value=0.05, max_value=60.0, read_only=True),
    Param('queue_depth', 50, 'Subscription history depth (messages) per topic; the bridge '
          'subscribes best-effort to streams, so a slow client never slows the graph.',
          min_value=1, max_value=10000, read_only=True),
    Param('attitude_topic', 'lct/attitude', 'Attitude estimate for the lct_body frame '
          '(relative names resolve in the bridge\'s namespace).', read_only=True),
    Param('truth_topic', 'truth/attitude', 'True attitude for the lct_body_truth frame '
          '(optional: used when the graph has it).', read_only=True),
    Param('fsm_command_topic', 'fsm/command', 'Mechanical FSM angles (rad) for the fsm_beam '
          'frame.', read_only=True),
    Param('frames_rate_hz', 50.0, 'Most frame-transform updates sent per second (the 3D '
          'panel needs no more than its frame rate).', min_value=1.0, max_value=1000.0,
          read_only=True),
    Param('fsm_params_file', '', 'YAML with the fsm_commander block (config/fsm.yaml): axis '
          'map, magnification and fold angle for the FSM and beam frames; empty = the chain '
          'defaults (equal to config/fsm.yaml).', read_only=True),
]


def _validate(values: dict) -> None:
    TopicFilter((), values['include_regex'], values['exclude_regex'])
    load_fsm_config(values['fsm_params_file'])


class LiveBridgeNode(LctNode):
    """Thin node: discovery, lazy raw subscriptions, the SDK server; frames from the core."""

    NODE_NAME = 'live_bridge'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # lazy: foxglove is slow to import; only __init__() needs it
        import foxglove

        # lazy: foxglove is slow to import; only __init__() needs it
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        self._fg = foxglove
        self.params = ParameterSet(self, PARAMS, _validate)
        p = self.params
        self.filter = TopicFilter((), p['include_regex'], p['exclude_regex'],
                                  p['include_hidden'])
        self.fsm_config = load_fsm_config(p['fsm_params_file'])
        self.fsm_q = frames.fsm_in_body(self.fsm_config.axis_map)
        self.frame_topics = {
            'attitude': self.resolve_topic_name(p['attitude_topic']),
            'truth': self.resolve_topic_name(p['truth_topic']),
            'fsm': self.resolve_topic_name(p['fsm_command_topic'])}
        self.min_frame_period_ns = int(1e9 / p['frames_rate_hz'])
        self.channels: dict[str, object] = {}          # topic -> foxglove Channel
        self.channel_types: dict[str, str] = {}
        self.topic_by_channel_id: dict[int, str] = {}
        self.ros_subs: dict[str, object] = {}           # topic -> rclpy subscription
        self.skipped: dict[str, str] = {}
        self.forwarded: Counter[str] = Counter()
        self.rejected_frames = 0
        self._q_body = None
        self._recent_body: dict[int, object] = {}
        self._q_truth = None
        self._beam_q = None
        self._last_frames_ns = 0
        self._closed = False

        # rclpy's EventsExecutor has no guard conditions: the server thread only raises a
        # flag, a 20 Hz timer (free when idle) changes the ROS subscriptions in the executor
        self._dirty = threading.Event()
        self.listener = SubscriptionCounter(self._dirty.set)
        self.frames_channel = FrameTransformsChannel(FRAMES_CHANNEL)
        self.scene_channel = SceneUpdateChannel(SCENE_CHANNEL)
        self.pointing_channel = foxglove.Channel(POINTING_CHANNEL, schema=POINTING_SCHEMA,
                                                 message_encoding='json')
        self._pairs = StampPairer()
        try:
            self.server = foxglove.start_server(
                name=f'lct_ff {self.get_fully_qualified_name()}', host=p['host'],
                port=p['port'], server_listener=self.listener)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            # exit 2 naming the parameters, like any other bad configuration
            raise ParameterStartupError(f'host/port: cannot serve on {p["host"]}:{p["port"]} '
                                        f'({exc})') from None
        self.port = self.server.port
        self.diag = Diagnostics(self, self._status)
        self.discover()
        self.create_timer(p['discovery_period_s'], self.discover)
        self.create_timer(1.0, self._send_scene)
        self.create_timer(0.05, self._on_wake)
        # the test and `lct-ff live` read this line for the port
        self.get_logger().info(f'serving the graph for Foxglove on ws://{p["host"]}:'
                               f'{self.port} (subprotocol {SUBPROTOCOL})')

    # ------------------------------------------------------------------ status
    def _status(self):
        level = WARN if self.skipped else OK
        msg = (f'{len(self.channels)} channels, {len(self.ros_subs)} subscribed, '
               f'{self.listener.subscriptions()} client subscriptions'
               + (f'; {len(self.skipped)} topics skipped' if self.skipped else ''))
        values = {'port': self.port, 'channels': len(self.channels),
                  'subscribed': len(self.ros_subs),
                  'client_subscriptions': self.listener.subscriptions(),
                  'rejected_frame_inputs': self.rejected_frames}
        values.update({f'forwarded/{t.lstrip("/")}': n for t, n in self.forwarded.items()})
        values.update({f'skipped/{t.lstrip("/")}': r for t, r in self.skipped.items()})
        return level, msg, values

    # ------------------------------------------------------------------ discovery
    def discover(self) -> None:
        """Advertise a channel per new topic, close the channels of vanished topics."""
        if self._closed:
            return
        seen = set()
        for name, types in self.get_topic_names_and_types():
            if not self.filter.accepts(name) or name in self.skipped:
                continue
            if len(types) != 1:
                self._skip(name, f'several types on one topic: {types}')
                continue
            if not self.count_publishers(name):
                continue
            seen.add(name)
            if name not in self.channels:
                self._advertise(name, types[0])
        for name in [n for n in self.channels if n not in seen]:
            self.get_logger().info(f'{name} has no publisher any more: channel closed')
            self._drop_subscription(name)
            channel = self.channels.pop(name)
            self.topic_by_channel_id.pop(channel.id(), None)
            self.channel_types.pop(name, None)
            channel.close()
        self._apply_subscriptions()

    def _skip(self, name: str, reason: str) -> None:
        self.skipped[name] = reason
        self.get_logger().warning(f'not serving {name}: {reason}')

    def _advertise(self, name: str, type_name: str) -> None:
        try:
            import_message_type(type_name)
            definition = full_definition(type_name)
        except LctFfError as exc:
            self._skip(name, str(exc))
            return
        pkg, _, short = type_name.split('/')
        schema = self._fg.Schema(name=f'{pkg}/msg/{short}', encoding='ros2msg',
                                 data=definition.encode())
        channel = self._fg.Channel(name, schema=schema, message_encoding='cdr')
        self.channels[name] = channel
        self.channel_types[name] = type_name
        self.topic_by_channel_id[channel.id()] = name
        self.get_logger().info(f'channel {name} [{type_name}]')

    # ------------------------------------------------------------------ subscriptions
    def _needed_topics(self) -> set[str]:
        wanted = self.listener.wanted_ids()
        need = {self.topic_by_channel_id[i] for i in wanted if i in self.topic_by_channel_id}
        if self.frames_channel.id() in wanted:
            need.update(t for t in self.frame_topics.values() if t in self.channels)
        if self.pointing_channel.id() in wanted:
            need.update(self.frame_topics[r] for r in ('attitude', 'truth')
                        if self.frame_topics[r] in self.channels)
        return need

    def _on_wake(self) -> None:
        if self._dirty.is_set():
            self._dirty.clear()
            self._apply_subscriptions()

    def _apply_subscriptions(self) -> None:
        """Subscribe on the ROS side to exactly the topics some client (or the frames) needs."""
        if self._closed:
            return
        need = self._needed_topics()
        for name in [n for n in self.ros_subs if n not in need]:
            self._drop_subscription(name)
        for name in need - set(self.ros_subs):
            self._subscribe(name)

    def _drop_subscription(self, name: str) -> None:
        sub = self.ros_subs.pop(name, None)
        if sub is not None:
            self.destroy_subscription(sub)

    def _qos(self, name: str) -> QoSProfile | None:
        offers = [qos_dict(i.qos_profile) for i in self.get_publishers_info_by_topic(name)]
        if not offers:
            return None
        latched = adapt_to_offers(offers)['durability'] == 'transient_local'
        if latched:
            # a latched topic (the target) is sent once: take it reliably, with its history
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # best effort: a reliable publisher serves it, and a slow client never blocks the graph
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(self.params['queue_depth']),
                          reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)

    def _subscribe(self, name: str) -> None:
        qos = self._qos(name)
        if qos is None:
            return
        msg_cls = import_message_type(self.channel_types[name])
        log = self.channels[name].log
        forwarded = self.forwarded
        frame_role = {t: r for r, t in self.frame_topics.items()}.get(name)

        def on_raw(data: bytes, _name=name) -> None:
            log(data)
            forwarded[_name] += 1
            if frame_role is not None:
                self._frame_input(frame_role, data)

        self.ros_subs[name] = self.create_subscription(msg_cls, name, on_raw, qos, raw=True)
        self.get_logger().info(f'subscribed to {name} for Foxglove')

    # ------------------------------------------------------------------ frames
    def _frame_input(self, role: str, data: bytes) -> None:
        try:
            if role == 'fsm':
                t_ns, mech = convert.vector3_from_msg(data, role)
                self._beam_q = frames.beam_from_mech(mech[:2], self.fsm_config)
                # the estimate the command was made from (same stamp), if it came in
                q = self._recent_body.get(t_ns)
                if q is not None:
                    self._q_body = q
                self._send_frames(t_ns)
            else:
                t_ns, q = convert.quaternion_from_msg(data, role)
                if role == 'attitude':
                    self._q_body = q
                    self._recent_body[t_ns] = q
                    if len(self._recent_body) > PAIR_DEPTH:
                        del self._recent_body[next(iter(self._recent_body))]
                    if self._beam_q is None:
                        self._send_frames(t_ns)
                    self._pair(t_ns, q, True)
                else:
                    self._q_truth = q
                    self._pair(t_ns, q, False)
        except LctFfError as exc:
            self.rejected_frames += 1
            self.get_logger().warning(f'frames: {exc}', throttle_duration_sec=5.0)

    def _pair(self, t_ns: int, q, is_estimate: bool) -> None:
        """Send ε, α once the estimate and the truth of stamp ``t_ns`` are both in."""
        pair = self._pairs.add(t_ns, q, is_estimate)
        if pair is not None:
            self.pointing_channel.log(pointing_record(t_ns, *pair))

    def _send_frames(self, t_ns: int) -> None:
        """One FrameTransforms of the whole tree, at most ``frames_rate_hz``."""
        now = time.monotonic_ns()
        if self._q_body is None or now - self._last_frames_ns < self.min_frame_period_ns:
            return
        self._last_frames_ns = now
        self.frames_channel.log(frame_transforms(self._fg.messages, t_ns, self._q_body,
                                                 self.fsm_q, self._beam_q, self._q_truth))

    def _send_scene(self) -> None:
        self.scene_channel.log(scene_update(self._fg.messages))

    # ------------------------------------------------------------------ shutdown
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.server.stop()
        except Exception:  # noqa: BLE001 - stopping a server that already failed
            pass
        print(f'[live_bridge] stopped; forwarded {sum(self.forwarded.values())} messages on '
              f'{len(self.forwarded)} topics', file=sys.stderr, flush=True)


main = main_for(LiveBridgeNode)

if __name__ == '__main__':
    sys.exit(main())
