// A Foxglove WebSocket client built from Foxglove's own packages, run by test/test_foxglove.py.
//
// It connects to the live bridge as the Foxglove app does (@foxglove/ws-protocol client over the
// `ws` WebSocket), subscribes to the requested topics and decodes every message the way
// Foxglove decodes a ROS 2 channel: the channel's `ros2msg` schema parsed by @foxglove/rosmsg
// (`parse(schema, {ros2: true})`), the CDR bytes read by @foxglove/rosmsg2-serialization's
// MessageReader; a `protobuf` channel (the bridge's foxglove.FrameTransforms / SceneUpdate) is
// decoded with protobufjs from the FileDescriptorSet in its schema, as Foxglove does; a `json`
// channel (the pointing error) with JSON.parse.
//
// usage: node live_client.mjs URL TOPIC[:COUNT][,TOPIC[:COUNT]...] COUNT TIMEOUT_MS
// (COUNT after a topic overrides the default COUNT for it). TOPIC list "*" with COUNT 0:
// subscribe to every channel, decode every message, keep only counts (a load test), and exit
// 0 at TIMEOUT_MS with {"counts": {topic: n}}.
// prints one JSON object: {"channels": [...], "messages": {topic: [decoded, ...]}}; exits 1 if
// some topic did not deliver its count of messages before TIMEOUT_MS (printed anyway).
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";
import WebSocket from "ws";

import { toJson } from "./json.mjs";

// CommonJS packages: their named exports come through the default import
const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const [url, topicList, countText, timeoutText] = process.argv.slice(2);
if (!url || !topicList) {
  console.error("usage: node live_client.mjs URL TOPIC[,TOPIC...] COUNT TIMEOUT_MS");
  process.exit(2);
}
const count = Number(countText ?? 10);
const wanted = Object.fromEntries(topicList.split(",").map((spec) => {
  const [topic, n] = spec.split(":");
  return [topic, n === undefined ? count : Number(n)];
}));
const everything = topicList === "*";
const topics = everything ? [] : Object.keys(wanted);
const counts = {};
const timeoutMs = Number(timeoutText ?? 20000);

function decoderFor(channel) {
  if (channel.encoding === "cdr" && channel.schemaEncoding === "ros2msg") {
    const reader = new MessageReader(parse(channel.schema, { ros2: true }));
    return (data) => reader.readMessage(data);
  }
  if (channel.encoding === "protobuf" && channel.schemaEncoding === "protobuf") {
    const bytes = Buffer.from(channel.schema, "base64");
    const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(bytes));
    const type = root.lookupType(channel.schemaName);
    return (data) => type.toObject(type.decode(data), { longs: Number, defaults: true });
  }
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (data) => JSON.parse(text.decode(data));
  }
  throw new Error(`${channel.topic}: no decoder for ${channel.encoding}/${channel.schemaEncoding}`);
}

// the foxglove-sdk server speaks `foxglove.sdk.v1` only; ws-protocol 0.8 offers
// `foxglove.websocket.v1`: offer both, as the current Foxglove app does
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const channels = [];
const decoders = new Map();
const topicBySub = new Map();
const messages = Object.fromEntries(topics.map((t) => [t, []]));
const errors = [];

let finished = false;
function finish(code) {
  if (finished) return;
  finished = true;
  try { client.close(); } catch { /* already closed */ }
  // exit only once the pipe has taken all of it (process.exit would cut it at 64 KiB)
  const result = everything ? { channels, counts, errors, protocol: ws.protocol }
    : { channels, messages, errors, protocol: ws.protocol };
  process.stdout.write(toJson(result) + "\n", () => process.exit(everything && !errors.length ? 0 : code));
}
const timer = setTimeout(() => finish(1), timeoutMs);

client.on("error", (err) => errors.push(String(err?.message ?? err)));
client.on("close", () => { if (errors.length) finish(1); });
client.on("advertise", (newChannels) => {
  for (const ch of newChannels) {
    channels.push({ id: ch.id, topic: ch.topic, encoding: ch.encoding,
                    schemaName: ch.schemaName, schemaEncoding: ch.schemaEncoding });
    if (!everything && !topics.includes(ch.topic)) continue;
    try {
      decoders.set(ch.id, decoderFor(ch));
    } catch (err) {
      errors.push(String(err.message));
      continue;
    }
    topicBySub.set(client.subscribe(ch.id), ch);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = topicBySub.get(subscriptionId);
  if (!ch) return;
  const box = everything ? null : messages[ch.topic];
  if (box && box.length >= wanted[ch.topic]) return;
  try {
    const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
    const value = decoders.get(ch.id)(bytes);
    if (everything) {
      counts[ch.topic] = (counts[ch.topic] ?? 0) + 1;
      return;
    }
    box.push({ receive_time_ns: timestamp, message: value });
  } catch (err) {
    errors.push(`${ch.topic}: ${err.message}`);
  }
  if (topics.every((t) => messages[t].length >= wanted[t])) {
    clearTimeout(timer);
    finish(errors.length ? 1 : 0);
  }
});
