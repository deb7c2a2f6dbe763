// Read a naming-toolkit trial MCAP the way Foxglove's TypeScript stack does, and print what it
// found as JSON on stdout: @mcap/core's indexed reader over a file handle, zstd chunks, protobuf
// messages decoded with protobufjs from the FileDescriptorSet stored in each schema record, JSON
// messages parsed. tests/recording/test_js_reader.py runs it and compares with what was written.
//
//   node read_mcap.mjs trial.mcap
import { open } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { decompress } from "fzstd";
import protobuf from "protobufjs";
import "protobufjs/ext/descriptor.js";

const path = process.argv[2];
const handle = await open(path, "r");
try {
  const reader = await McapIndexedReader.Initialize({
    readable: new FileHandleReadable(handle),
    decompressHandlers: {
      zstd: (buffer, size) => decompress(buffer, new Uint8Array(Number(size))),
    },
  });

  const types = new Map(); // schema id -> protobufjs Type
  for (const [id, schema] of reader.schemasById) {
    if (schema.encoding === "protobuf") {
      const root = protobuf.Root.fromDescriptor(schema.data);
      types.set(id, root.lookupType(schema.name));
    }
  }

  const counts = {};
  const first = {};
  const schemas = {};
  const encodings = {};
  for await (const message of reader.readMessages()) {
    const channel = reader.channelsById.get(message.channelId);
    const topic = channel.topic;
    counts[topic] = (counts[topic] ?? 0) + 1;
    schemas[topic] = reader.schemasById.get(channel.schemaId)?.name ?? "";
    encodings[topic] = channel.messageEncoding;
    if (topic in first) continue;
    let sample;
    if (channel.messageEncoding === "json") {
      sample = JSON.parse(new TextDecoder().decode(message.data));
    } else {
      const decoded = types.get(channel.schemaId).decode(message.data);
      sample = summarise(types.get(channel.schemaId).toObject(decoded, { longs: String, bytes: Array }));
    }
    first[topic] = { log_time_ns: message.logTime.toString(), sample };
  }

  const metadata = {};
  for await (const record of reader.readMetadata()) {
    metadata[record.name] = Object.fromEntries(record.metadata);
  }
  const attachments = {};
  for await (const record of reader.readAttachments()) {
    attachments[record.name] = new TextDecoder().decode(record.data);
  }
  const out = {
    library: reader.header.library,
    message_count: reader.statistics?.messageCount.toString(),
    counts,
    schemas,
    encodings,
    first,
    metadata,
    attachments,
  };
  process.stdout.write(JSON.stringify(out) + "\n");
} finally {
  await handle.close();
}

// Image bytes are long: keep their length and the first and last few values.
function summarise(object) {
  if (Array.isArray(object.data)) {
    const data = object.data;
    object.data = { length: data.length, head: data.slice(0, 16), tail: data.slice(-16) };
  }
  return object;
}
