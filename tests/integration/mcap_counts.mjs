// Counts a recording's messages with the TypeScript MCAP implementation (@mcap/core),
// twice: through the summary index (McapIndexedReader) and record by record
// (McapStreamReader).  Prints one JSON object.  Usage: node mcap_counts.mjs FILE.mcap
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";
import { open, readFile } from "node:fs/promises";

const file = process.argv[2];
const decompressHandlers = { zstd: (buf, size) => decompress(buf, new Uint8Array(Number(size))) };

const fh = await open(file, "r");
const readable = {
  size: async () => BigInt((await fh.stat()).size),
  read: async (offset, size) => {
    const out = new Uint8Array(Number(size));
    await fh.read(out, 0, Number(size), Number(offset));
    return out;
  },
};
const indexed = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const byTopicIndexed = {};
for await (const msg of indexed.readMessages({ validateCrcs: true })) {
  const topic = indexed.channelsById.get(msg.channelId).topic;
  byTopicIndexed[topic] = (byTopicIndexed[topic] ?? 0) + 1;
}
const statistics = {};
for (const [id, n] of indexed.statistics.channelMessageCounts) {
  statistics[indexed.channelsById.get(id).topic] = Number(n);
}
const schemas = {};
for (const ch of indexed.channelsById.values()) {
  schemas[ch.topic] = indexed.schemasById.get(ch.schemaId)?.name ?? null;
}
await fh.close();

const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(await readFile(file));
const channels = new Map();
const byTopicStream = {};
const metadata = [];
let rec;
while ((rec = stream.nextRecord()) !== undefined) {
  if (rec.type === "Channel") channels.set(rec.id, rec.topic);
  else if (rec.type === "Message") {
    const topic = channels.get(rec.channelId);
    byTopicStream[topic] = (byTopicStream[topic] ?? 0) + 1;
  } else if (rec.type === "Metadata") metadata.push(rec.name);
}
console.log(JSON.stringify({
  messageCount: Number(indexed.statistics.messageCount),
  indexed: byTopicIndexed, stream: byTopicStream, statistics, schemas, metadata, done: stream.done(),
}));
