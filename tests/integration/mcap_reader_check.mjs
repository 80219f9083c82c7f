#!/usr/bin/env node
// An MCAP file read back by an independent implementation: npm @mcap/core, the TypeScript
// reader of Foxglove's own tools (installed in web/ as a devDependency). Two readers of it must
// both accept the file:
//   * McapIndexedReader: trailing magic, Footer, summary (its CRC checked by the reader), Schemas,
//     Channels, Statistics, Chunk Indexes, then readMessages() through the Message Indexes (each
//     index entry must point at a Message with that log time; chunk CRCs checked);
//   * McapStreamReader (validateCrcs: true): every byte from the leading magic to the trailing
//     one, record by record, chunks opened and their CRCs checked, no byte left over.
// Then it checks what the two saw against each other and against the file's own claims:
//   * the same messages (channel, sequence, log time) from both readers;
//   * readMessages() yields them in log-time order (the index is consistent);
//   * Statistics: message, schema, channel and chunk counts, per-channel counts, start/end times;
//   * Data End's data_section_crc: CRC-32 of the bytes from the start of the file up to Data End;
//   * payloads of "json" channels parse as JSON.
// Prints one JSON line:
//   {"ok":true,"channels":{TOPIC:{"schema":NAME|null,"encoding":ENC,"messages":N,
//    "monotonic":BOOL}},"statistics":{...},"chunks":N}
// where "monotonic" says whether the channel's log times never decrease in file order.
//
//   node tests/integration/mcap_reader_check.mjs FILE.mcap [--expect-json EXPECT.json]
// EXPECT.json is {"TOPIC": message count, ...}: the file must hold these topics with these counts,
// and no message on any other topic. Exit 0 on success, 1 on any failure or exception, 2 on bad usage.

import fs from 'node:fs';
import { createRequire } from 'node:module';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import zlib from 'node:zlib';

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, '../../web/package.json'));
const { McapIndexedReader, McapStreamReader } = require('@mcap/core');

function usage(message) {
  console.error(`${message}\nusage: node mcap_reader_check.mjs FILE.mcap [--expect-json EXPECT.json]`);
  process.exit(2);
}

function parseArgs(argv) {
  let file;
  let expectJson;
  for (let i = 0; i < argv.length; ++i) {
    if (argv[i] === '--expect-json') {
      if (i + 1 >= argv.length) usage('--expect-json needs a file');
      expectJson = argv[++i];
    } else if (argv[i].startsWith('--')) {
      usage(`unknown option ${argv[i]}`);
    } else if (file === undefined) {
      file = argv[i];
    } else {
      usage(`unexpected argument ${argv[i]}`);
    }
  }
  if (file === undefined) usage('no MCAP file given');
  return { file, expectJson };
}

// IReadable over a file handle: random access, as a viewer reads a large recording.
function fileReadable(handle, sizeBytes) {
  return {
    size: async () => BigInt(sizeBytes),
    read: async (offset, length) => {
      const buffer = Buffer.alloc(Number(length));
      let done = 0;
      while (done < buffer.length) {
        const { bytesRead } = await handle.read(buffer, done, buffer.length - done,
          Number(offset) + done);
        if (bytesRead === 0) throw new Error(`read past the end at ${Number(offset) + done}`);
        done += bytesRead;
      }
      return new Uint8Array(buffer.buffer, buffer.byteOffset, buffer.length);
    },
  };
}

const messageKey = (m) => `${m.channelId}/${m.sequence}/${m.logTime}`;

async function main() {
  const { file, expectJson } = parseArgs(process.argv.slice(2));
  const errors = [];
  const expect = (ok, what) => {
    if (!ok) errors.push(what);
  };
  const bytes = await fs.promises.readFile(file);

  // The indexed reader, as Foxglove opens a file.
  const handle = await fs.promises.open(file, 'r');
  let indexed;
  const indexedKeys = [];
  const indexedCounts = new Map();
  try {
    indexed = await McapIndexedReader.Initialize({ readable: fileReadable(handle, bytes.length) });
    let previousLogTime;
    for await (const message of indexed.readMessages()) {
      if (previousLogTime !== undefined && message.logTime < previousLogTime) {
        errors.push(`readMessages() out of log-time order: ${message.logTime} after ${previousLogTime}`);
      }
      previousLogTime = message.logTime;
      indexedKeys.push(messageKey(message));
      indexedCounts.set(message.channelId, (indexedCounts.get(message.channelId) ?? 0) + 1);
      const channel = indexed.channelsById.get(message.channelId);
      if (channel === undefined) {
        errors.push(`indexed message on channel ${message.channelId} absent from the summary`);
      } else if (channel.messageEncoding === 'json') {
        try {
          JSON.parse(new TextDecoder('utf-8', { fatal: true }).decode(message.data));
        } catch (error) {
          errors.push(`${channel.topic} #${message.sequence}: payload is not JSON (${error.message})`);
        }
      }
    }
  } finally {
    await handle.close();
  }

  // The stream reader over every byte.
  const stream = new McapStreamReader({ validateCrcs: true, includeChunks: true });
  stream.append(new Uint8Array(bytes.buffer, bytes.byteOffset, bytes.length));
  const streamKeys = [];
  const streamTopics = new Map();  // channel id -> { counts, monotonic, lastLogTime }
  let streamChunks = 0;
  for (let record; (record = stream.nextRecord()); ) {
    if (record.type === 'Chunk') {
      ++streamChunks;
    } else if (record.type === 'Message') {
      streamKeys.push(messageKey(record));
      const seen = streamTopics.get(record.channelId) ?? { messages: 0, monotonic: true };
      if (seen.lastLogTime !== undefined && record.logTime < seen.lastLogTime) seen.monotonic = false;
      seen.lastLogTime = record.logTime;
      ++seen.messages;
      streamTopics.set(record.channelId, seen);
    }
  }
  expect(stream.done(), 'the stream reader did not reach the Footer and trailing magic');
  expect(stream.bytesRemaining() === 0, `${stream.bytesRemaining()} bytes left after the file`);

  // The two readers saw the same messages.
  expect(indexedKeys.length === streamKeys.length,
    `indexed reader: ${indexedKeys.length} messages, stream reader: ${streamKeys.length}`);
  const sortedIndexed = [...indexedKeys].sort();
  const sortedStream = [...streamKeys].sort();
  expect(sortedIndexed.every((key, i) => key === sortedStream[i]),
    'the indexed and stream readers saw different messages');

  // Statistics against what was read.
  const statistics = indexed.statistics;
  expect(statistics !== undefined, 'no Statistics record');
  if (statistics !== undefined) {
    expect(statistics.messageCount === BigInt(streamKeys.length),
      `statistics.messageCount ${statistics.messageCount}, read ${streamKeys.length}`);
    expect(statistics.schemaCount === indexed.schemasById.size,
      `statistics.schemaCount ${statistics.schemaCount}, summary ${indexed.schemasById.size}`);
    expect(statistics.channelCount === indexed.channelsById.size,
      `statistics.channelCount ${statistics.channelCount}, summary ${indexed.channelsById.size}`);
    expect(statistics.chunkCount === indexed.chunkIndexes.length,
      `statistics.chunkCount ${statistics.chunkCount}, ${indexed.chunkIndexes.length} chunk indexes`);
    for (const [channelId, count] of statistics.channelMessageCounts) {
      const read = streamTopics.get(channelId)?.messages ?? 0;
      expect(count === BigInt(read), `channel ${channelId}: statistics ${count}, read ${read}`);
    }
    for (const channelId of streamTopics.keys()) {
      expect(statistics.channelMessageCounts.has(channelId),
        `channel ${channelId} missing from statistics.channelMessageCounts`);
    }
    if (streamKeys.length > 0) {
      const logTimes = streamKeys.map((key) => BigInt(key.split('/')[2]));
      const min = logTimes.reduce((a, b) => (b < a ? b : a));
      const max = logTimes.reduce((a, b) => (b > a ? b : a));
      expect(statistics.messageStartTime === min,
        `statistics.messageStartTime ${statistics.messageStartTime}, earliest ${min}`);
      expect(statistics.messageEndTime === max,
        `statistics.messageEndTime ${statistics.messageEndTime}, latest ${max}`);
    }
  }
  expect(streamChunks === indexed.chunkIndexes.length,
    `${streamChunks} Chunk records, ${indexed.chunkIndexes.length} Chunk Index records`);

  // Data End's CRC (neither reader checks it). zlib.crc32 arrived in node 20.15 / 22.2.
  if (typeof zlib.crc32 === 'function' && indexed.dataSectionCrc !== undefined) {
    const crc = zlib.crc32(bytes.subarray(0, Number(indexed.dataEndOffset)));
    expect(crc === indexed.dataSectionCrc,
      `data_section_crc ${indexed.dataSectionCrc}, computed ${crc}`);
  } else if (indexed.dataSectionCrc === undefined) {
    errors.push('data_section_crc is 0 (not available)');
  }

  const channels = {};
  for (const channel of indexed.channelsById.values()) {
    const seen = streamTopics.get(channel.id) ?? { messages: 0, monotonic: true };
    expect((indexedCounts.get(channel.id) ?? 0) === seen.messages,
      `${channel.topic}: indexed ${indexedCounts.get(channel.id) ?? 0}, stream ${seen.messages}`);
    expect(channels[channel.topic] === undefined, `topic ${channel.topic} on two channels`);
    channels[channel.topic] = {
      schema: channel.schemaId === 0 ? null : (indexed.schemasById.get(channel.schemaId)?.name ?? null),
      encoding: channel.messageEncoding,
      messages: seen.messages,
      monotonic: seen.monotonic,
    };
    if (channel.schemaId !== 0) {
      expect(indexed.schemasById.has(channel.schemaId),
        `${channel.topic}: schema ${channel.schemaId} absent from the summary`);
    }
  }

  if (expectJson !== undefined) {
    const expected = JSON.parse(await fs.promises.readFile(expectJson, 'utf8'));
    for (const [topic, count] of Object.entries(expected)) {
      expect(channels[topic] !== undefined, `expected topic ${topic} absent`);
      if (channels[topic] !== undefined) {
        expect(channels[topic].messages === count,
          `${topic}: ${channels[topic].messages} messages, expected ${count}`);
      }
    }
    // A topic left out of EXPECT.json is expected to have no messages.
    for (const [topic, channel] of Object.entries(channels)) {
      expect(Object.hasOwn(expected, topic) || channel.messages === 0,
        `unexpected topic ${topic} (${channel.messages} messages)`);
    }
  }

  const topicOf = (channelId) => indexed.channelsById.get(channelId)?.topic ?? `#${channelId}`;
  const report = {
    ok: errors.length === 0,
    channels,
    statistics: statistics === undefined ? null : {
      messageCount: Number(statistics.messageCount),
      schemaCount: statistics.schemaCount,
      channelCount: statistics.channelCount,
      chunkCount: statistics.chunkCount,
      messageStartTime: statistics.messageStartTime.toString(),
      messageEndTime: statistics.messageEndTime.toString(),
      channelMessageCounts: Object.fromEntries([...statistics.channelMessageCounts].map(
        ([channelId, count]) => [topicOf(channelId), Number(count)])),
    },
    chunks: indexed.chunkIndexes.length,
  };
  if (errors.length > 0) report.errors = errors;
  console.log(JSON.stringify(report));
  return errors.length === 0 ? 0 : 1;
}

main().then(
  (code) => process.exit(code),
  (error) => {
    console.log(JSON.stringify({ ok: false, error: String(error?.stack ?? error) }));
    process.exit(1);
  },
);
