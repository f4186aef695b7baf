// Decode every message of an MCAP file with the libraries Foxglove uses: @mcap/core reads the
// file, @foxglove/rosmsg parses each channel's embedded ros2msg schema, and
// @foxglove/rosmsg2-serialization decodes the CDR. Prints one JSON line:
// {"counts": {topic: n}, "errors": [...], "sample": {topic: first message}}; exit 1 on any error.
import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const reader = new McapStreamReader();
reader.append(readFileSync(process.argv[2]));
const schemas = new Map();
const channels = new Map();
const counts = {};
const sample = {};
const errors = [];
for (let rec; (rec = reader.nextRecord()); ) {
  if (rec.type === "Schema") {
    schemas.set(rec.id, rec);
  } else if (rec.type === "Channel") {
    if (channels.has(rec.id) || rec.topic in counts) continue; // the summary repeats channels
    const schema = schemas.get(rec.schemaId);
    try {
      const text = new TextDecoder().decode(schema.data);
      channels.set(rec.id, { topic: rec.topic, reader: new MessageReader(parse(text, { ros2: true })) });
    } catch (e) {
      errors.push(`${rec.topic} (${schema?.name}): ${e.message}`);
    }
    counts[rec.topic] = 0;
  } else if (rec.type === "Message") {
    const ch = channels.get(rec.channelId);
    if (!ch) continue;
    try {
      const msg = ch.reader.readMessage(rec.data);
      if (counts[ch.topic] === 0) sample[ch.topic] = msg;
      counts[ch.topic] += 1;
    } catch (e) {
      errors.push(`${ch.topic}: ${e.message}`);
    }
  }
}
if (!reader.done()) errors.push("file is not a complete MCAP");
const replacer = (k, v) => (typeof v === "bigint" ? Number(v) : v);
console.log(JSON.stringify({ counts, errors: errors.slice(0, 20), sample }, replacer));
process.exit(errors.length ? 1 : 0);
