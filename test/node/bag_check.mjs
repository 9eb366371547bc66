// Open MCAP files as Foxglove does and decode every message, run by test/test_foxglove.py.
//
// @mcap/core's McapIndexedReader (Foxglove's MCAP reader) reads the summary and the chunk
// indexes, decompresses chunks with fzstd (zstd) and lz4js (lz4), checks CRCs, and every
// message of a `cdr` channel with a `ros2msg` schema is decoded by
// @foxglove/rosmsg2-serialization's MessageReader over the schema parsed by @foxglove/rosmsg.
//
// usage: node bag_check.mjs FILE.mcap [FILE.mcap ...]
// prints one JSON object per file: {file, profile, library, channels: {topic: {schemaName,
// count, decodeErrors, first, last}}, errors}; exit 1 if any message failed to decode.
import { open } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import * as fzstd from "fzstd";
import lz4 from "lz4js";

import { toJson } from "./json.mjs";

const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const decompressHandlers = {
  zstd: (buffer, decompressedSize) => fzstd.decompress(buffer, new Uint8Array(Number(decompressedSize))),
  lz4: (buffer, decompressedSize) => lz4.decompress(buffer, Number(decompressedSize)),
};

async function fileReadable(path) {
  const handle = await open(path, "r");
  const { size } = await handle.stat();
  return {
    handle,
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      const { bytesRead } = await handle.read(buf, 0, buf.length, Number(offset));
      if (bytesRead !== buf.length) throw new Error(`short read at ${offset}: ${bytesRead} of ${length}`);
      return buf;
    },
  };
}

async function check(path) {
  const readable = await fileReadable(path);
  const out = { file: path, channels: {}, errors: [] };
  try {
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    out.profile = reader.header.profile;
    out.library = reader.header.library;
    const decoders = new Map();
    for (const [id, ch] of reader.channelsById) {
      const schema = reader.schemasById.get(ch.schemaId);
      const entry = { schemaName: schema?.name ?? null, schemaEncoding: schema?.encoding ?? null,
                      messageEncoding: ch.messageEncoding, count: 0, decodeErrors: 0,
                      first: null, last: null };
      out.channels[ch.topic] = entry;
      if (ch.messageEncoding !== "cdr" || schema?.encoding !== "ros2msg") {
        out.errors.push(`${ch.topic}: not a ros2msg/cdr channel (${schema?.encoding}/${ch.messageEncoding})`);
        continue;
      }
      try {
        const text = new TextDecoder().decode(schema.data);
        decoders.set(id, new MessageReader(parse(text, { ros2: true })));
      } catch (err) {
        out.errors.push(`${ch.topic}: schema ${schema.name} does not parse: ${err.message}`);
      }
    }
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      const ch = reader.channelsById.get(msg.channelId);
      const entry = out.channels[ch.topic];
      entry.count += 1;
      const dec = decoders.get(msg.channelId);
      if (!dec) continue;
      try {
        const value = dec.readMessage(msg.data);
        const record = { log_time_ns: msg.logTime, publish_time_ns: msg.publishTime, message: value };
        if (entry.first === null) entry.first = record;
        entry.last = record;
      } catch (err) {
        entry.decodeErrors += 1;
        if (entry.decodeErrors === 1) out.errors.push(`${ch.topic}: ${err.message}`);
      }
    }
  } catch (err) {
    out.errors.push(String(err?.message ?? err));
  } finally {
    await readable.handle.close();
  }
  return out;
}

const files = process.argv.slice(2);
if (!files.length) {
  console.error("usage: node bag_check.mjs FILE.mcap [FILE.mcap ...]");
  process.exit(2);
}
let failed = false;
for (const f of files) {
  const result = await check(f);
  failed ||= result.errors.length > 0;
  process.stdout.write(toJson(result) + "\n");
}
// no process.exit(): it would cut a piped stdout short; the exit code is set instead
process.exitCode = failed ? 1 : 0;
