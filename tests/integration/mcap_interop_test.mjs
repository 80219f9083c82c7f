#!/usr/bin/env node
// Our MCAP reader (record::McapReader, through the mcap_read_dump driver) on files written by an
// independent implementation: npm @mcap/core's McapWriter, the TypeScript writer of Foxglove's
// own tools (installed in web/ as a devDependency). Each file holds JSON channels with and
// without a schema, an image-like payload (a foxglove.CompressedImage with 48 KiB of base64
// data), log times that are not monotonic across channels, an attachment and a metadata record;
// the reader must give back exactly the header, schemas, channels and messages (channel,
// sequence, log and publish time, every byte of data) in the order they were written:
//   * chunked.mcap: small uncompressed chunks, message indexes, summary (also read with
//     --ignore-summary, by scanning);
//   * zstd.mcap, lz4.mcap: the same chunks compressed by the zstd and lz4 command-line tools
//     (Debian's zstd and lz4 packages), as McapWriter's compressChunk hook is meant to be used;
//   * unchunked.mcap: messages outside chunks, a summary without chunk indexes;
//   * no_summary.mcap: no summary, no indexes, no statistics;
//   * truncated.mcap: chunked.mcap cut in the middle: its complete chunks' messages, a prefix.
//
//   node tests/integration/mcap_interop_test.mjs --reader PATH/mcap_read_dump --out DIR
// Exit 0 on success, 1 on failure, 2 on bad usage.

import { spawnSync } from 'node:child_process';
import crypto from 'node:crypto';
import fs from 'node:fs';
import { createRequire } from 'node:module';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, '../../web/package.json'));
const { McapWriter } = require('@mcap/core');

const args = { reader: null, out: null };
for (let i = 2; i < process.argv.length; i++) {
  const a = process.argv[i];
  if (a === '--reader' && i + 1 < process.argv.length) args.reader = process.argv[++i];
  else if (a === '--out' && i + 1 < process.argv.length) args.out = process.argv[++i];
  else args.reader = null;
}
if (!args.reader || !args.out) {
  console.error('usage: node tests/integration/mcap_interop_test.mjs --reader MCAP_READ_DUMP --out DIR');
  process.exit(2);
}
fs.mkdirSync(args.out, { recursive: true });

const failures = [];
const expect = (ok, what) => {
  if (!ok) failures.push(what);
  return ok;
};
const say = (line) => console.log(line);

// In-memory IWritable.
class Buffered {
  constructor() { this.chunks = []; this.size = 0n; }
  async write(buffer) { this.chunks.push(Buffer.from(buffer)); this.size += BigInt(buffer.byteLength); }
  position() { return this.size; }
  bytes() { return Buffer.concat(this.chunks); }
}

function compressWith(tool) {
  return (data) => {
    const r = spawnSync(tool, ['-q', '-c'], { input: Buffer.from(data), maxBuffer: 1 << 28 });
    if (r.status !== 0) throw new Error(`${tool} failed: ${r.stderr}`);
    return { compression: tool, compressedData: new Uint8Array(r.stdout) };
  };
}

const text = (s) => new TextEncoder().encode(s);
const T0 = 1_700_000_000_000_000_000n;

// The content every file holds: what the reader must give back.
function content() {
  const random = crypto.createHash('sha256');
  const schemas = [
    { name: 'foxglove.CompressedImage', encoding: 'jsonschema', data: text('{"type":"object"}') },
    { name: 'demo.Joints', encoding: 'jsonschema', data: text('{"type":"object","title":"joints"}') },
  ];
  const channels = [
    { schema: 0, topic: '/camera/left/image', messageEncoding: 'json', metadata: new Map() },
    { schema: 1, topic: '/robot/joints', messageEncoding: 'json', metadata: new Map([['rate', '100 Hz'], ['frame', 'R']]) },
    { schema: null, topic: '/log', messageEncoding: 'json', metadata: new Map() },
  ];
  const messages = [];
  for (let i = 0; i < 40; i++) {
    const t = T0 + BigInt(i) * 50_000_000n;
    random.update(String(i));
    const pixels = Buffer.alloc(36 * 1024);
    for (let k = 0; k < pixels.length; k += 32) random.copy().digest().copy(pixels, k);
    if (i % 4 === 0) {
      messages.push({ channel: 0, sequence: i, logTime: t - 3_000_000n, publishTime: t,
        data: text(JSON.stringify({ timestamp: { sec: Number(t / 1_000_000_000n), nsec: 0 }, frame_id: 'E',
          format: 'jpeg', data: pixels.toString('base64') })) });
    }
    messages.push({ channel: 1, sequence: 1000 + i, logTime: t, publishTime: t + 1n,
      data: text(JSON.stringify({ position: [i * 0.1, -i, 3.5e-7], name: 'joint' })) });
    if (i % 10 === 5) {
      messages.push({ channel: 2, sequence: i, logTime: t + 7n, publishTime: t + 7n,
        data: text(JSON.stringify({ message: `grasp ${i} — ça marche ✓`, level: 2 })) });
    }
  }
  return { schemas, channels, messages };
}

async function write(file, options) {
  const { schemas, channels, messages } = content();
  const out = new Buffered();
  const writer = new McapWriter({ writable: out, ...options });
  await writer.start({ profile: 'interop', library: 'mcap_interop_test (@mcap/core)' });
  const schemaIds = [];
  for (const s of schemas) schemaIds.push(await writer.registerSchema(s));
  const channelIds = [];
  for (const c of channels) {
    channelIds.push(await writer.registerChannel({
      schemaId: c.schema === null ? 0 : schemaIds[c.schema], topic: c.topic,
      messageEncoding: c.messageEncoding, metadata: c.metadata,
    }));
  }
  for (const [i, m] of messages.entries()) {
    await writer.addMessage({ channelId: channelIds[m.channel], sequence: m.sequence, logTime: m.logTime,
      publishTime: m.publishTime, data: m.data });
    if (i === 10) {
      await writer.addAttachment({ name: 'calibration.yaml', logTime: m.logTime, createTime: m.logTime,
        mediaType: 'text/yaml', data: text('K: [1, 0, 0]\n') });
      await writer.addMetadata({ name: 'rig', metadata: new Map([['serial', '42']]) });
    }
  }
  await writer.end();
  const bytes = out.bytes();
  fs.writeFileSync(path.join(args.out, file), bytes);
  return { schemas, channels, messages, schemaIds, channelIds, bytes };
}

const hex = (u8) => Buffer.from(u8).toString('hex');

function dump(file, extra = []) {
  const r = spawnSync(args.reader, [path.join(args.out, file), ...extra], { encoding: 'utf8', maxBuffer: 1 << 28 });
  const lines = r.stdout.split('\n').filter((l) => l.length > 0).map((l) => JSON.parse(l));
  return { status: r.status, stderr: r.stderr, head: lines[0], messages: lines.slice(1) };
}

function check(label, written, read, { prefix = false, summary }) {
  if (!expect(read.status === 0, `${label}: reader exit ${read.status}: ${JSON.stringify(read.messages.at(-1) ?? read.head)} ${read.stderr}`)) return;
  const { head, messages } = read;
  expect(head.has_summary === summary, `${label}: has_summary ${head.has_summary}, expected ${summary}`);
  expect(head.profile === 'interop' && head.library === 'mcap_interop_test (@mcap/core)',
    `${label}: header ${head.profile} / ${head.library}`);
  for (const [i, s] of written.schemas.entries()) {
    const got = head.schemas.find((x) => x.id === written.schemaIds[i]);
    expect(got && got.name === s.name && got.encoding === s.encoding && got.data === new TextDecoder().decode(s.data),
      `${label}: schema ${s.name}: ${JSON.stringify(got)}`);
  }
  for (const [i, c] of written.channels.entries()) {
    const got = head.channels.find((x) => x.id === written.channelIds[i]);
    const schemaId = c.schema === null ? 0 : written.schemaIds[c.schema];
    expect(got && got.topic === c.topic && got.message_encoding === c.messageEncoding && got.schema_id === schemaId &&
      JSON.stringify(got.metadata) === JSON.stringify(Object.fromEntries([...c.metadata].sort())),
    `${label}: channel ${c.topic}: ${JSON.stringify(got)}`);
  }
  const want = written.messages;
  if (prefix) {
    expect(messages.length > 0 && messages.length < want.length,
      `${label}: ${messages.length} messages of ${want.length} read from the cut file`);
    expect(head.truncation.length > 0, `${label}: no truncation reported`);
  } else {
    expect(messages.length === want.length, `${label}: ${messages.length} messages, ${want.length} written`);
    expect(head.truncation === '', `${label}: truncation "${head.truncation}"`);
  }
  let bytes = 0;
  for (let i = 0; i < Math.min(messages.length, want.length); i++) {
    const got = messages[i];
    const m = want[i];
    const same = got.channel === written.channelIds[m.channel] && got.sequence === m.sequence &&
      got.log_time === m.logTime.toString() && got.publish_time === m.publishTime.toString() && got.data === hex(m.data);
    if (!expect(same, `${label}: message ${i} differs: read channel ${got.channel} seq ${got.sequence} ` +
      `log ${got.log_time} (${got.data.length / 2} bytes); wrote channel ${written.channelIds[m.channel]} ` +
      `seq ${m.sequence} log ${m.logTime} (${m.data.length} bytes)`)) break;
    bytes += m.data.length;
  }
  say(`${label}: ${messages.length} messages (${bytes} bytes of data) read back exactly` +
    (prefix ? `, cut file: ${head.truncation}` : ''));
}

try {
  const chunked = await write('chunked.mcap', { chunkSize: 16 * 1024 });
  check('chunked', chunked, dump('chunked.mcap'), { summary: true });
  check('chunked --ignore-summary', chunked, dump('chunked.mcap', ['--ignore-summary']), { summary: false });
  check('zstd', await write('zstd.mcap', { chunkSize: 16 * 1024, compressChunk: compressWith('zstd') }),
    dump('zstd.mcap'), { summary: true });
  check('lz4', await write('lz4.mcap', { chunkSize: 16 * 1024, compressChunk: compressWith('lz4') }),
    dump('lz4.mcap'), { summary: true });
  check('unchunked', await write('unchunked.mcap', { useChunks: false }), dump('unchunked.mcap'), { summary: true });
  const bare = await write('no_summary.mcap', {
    useSummaryOffsets: false, useStatistics: false, useChunkIndex: false, useMessageIndex: false,
    useAttachmentIndex: false, useMetadataIndex: false, repeatSchemas: false, repeatChannels: false,
    chunkSize: 16 * 1024,
  });
  check('no_summary', bare, dump('no_summary.mcap'), { summary: false });
  fs.writeFileSync(path.join(args.out, 'truncated.mcap'), chunked.bytes.subarray(0, Math.floor(chunked.bytes.length * 0.6)));
  check('truncated', chunked, dump('truncated.mcap'), { summary: false, prefix: true });
  // A chunk with one byte changed: the CRC McapWriter computed catches it.
  const damaged = Buffer.from(chunked.bytes);
  let firstChunk = 8;
  while (damaged[firstChunk] !== 0x06) firstChunk += 9 + Number(damaged.readBigUInt64LE(firstChunk + 1));
  damaged[firstChunk + 400] ^= 0x20;
  fs.writeFileSync(path.join(args.out, 'damaged.mcap'), damaged);
  const bad = dump('damaged.mcap');
  const last = bad.messages.at(-1) ?? bad.head;
  expect(bad.status === 1 && last && typeof last.error === 'string' && /CRC mismatch/.test(last.error),
    `damaged: exit ${bad.status}, ${JSON.stringify(last)}`);
  say(`damaged: ${last && last.error}`);
} catch (e) {
  failures.push(`error: ${e.stack ?? e}`);
}
for (const f of failures) console.log(`FAIL ${f}`);
console.log(JSON.stringify({ ok: failures.length === 0, failures: failures.length }));
process.exit(failures.length === 0 ? 0 : 1);
