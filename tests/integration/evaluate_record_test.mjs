#!/usr/bin/env node
// `needlepick evaluate --record DIR` as a user records an evaluation to look at its trials in
// Foxglove: two trials with the tool loop on and off, one MCAP file per trial, each read back by
// independent readers (npm @mcap/core: mcap_reader_check.mjs for the file's structure, and
// McapIndexedReader here for its content):
//   * the command's JSON names every file ("recording" per trial, "recordings" in total) and
//     the files exist under the names it gives;
//   * each file holds the live stream's channels with their schemas (the same list `run`
//     advertises), as many messages as the trial result says, every message valid against
//     Foxglove's published JSON schema (npm @foxglove/schemas, checked with npm ajv) or the
//     channel's own schema, log times monotonic per channel and equal to the message stamps;
//   * both eyes' images and the annotations of one frame carry the same stamp; the task's
//     transitions are on /log; the needle was tracked (/needle/pose) and the grasp planned;
//   * recording changes no trial: the same command without --record gives the same results;
//   * a folder that cannot be written ends the command with exit 1 and error code "io" before
//     any trial runs.
//
//   node tests/integration/evaluate_record_test.mjs --binary PATH/needlepick --out DIR
// Exit 0 on success, 1 on failure, 2 on bad usage.

import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import { createRequire } from 'node:module';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { checker } from './controller_api.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, '../../web/package.json'));
const { McapIndexedReader } = require('@mcap/core');
const Ajv = require('ajv');
const foxgloveSchemas = require('@foxglove/schemas/jsonschema');
const READER = path.join(here, 'mcap_reader_check.mjs');
const TRIALS = 2;

const { say, expect, failures } = checker();

const args = { binary: null, out: null };
for (let i = 2; i < process.argv.length; i++) {
  const a = process.argv[i];
  if (a === '--binary' && i + 1 < process.argv.length) args.binary = process.argv[++i];
  else if (a === '--out' && i + 1 < process.argv.length) args.out = process.argv[++i];
  else {
    console.error('usage: node tests/integration/evaluate_record_test.mjs --binary NEEDLEPICK --out DIR');
    process.exit(2);
  }
}
if (!args.binary || !args.out) {
  console.error('usage: node tests/integration/evaluate_record_test.mjs --binary NEEDLEPICK --out DIR');
  process.exit(2);
}
fs.rmSync(args.out, { recursive: true, force: true });
fs.mkdirSync(args.out, { recursive: true });

function evaluate(extra) {
  const r = spawnSync(args.binary, ['evaluate', '--trials', String(TRIALS), '--seed', '3', ...extra],
    { encoding: 'utf8', maxBuffer: 64 << 20 });
  let json = null;
  try {
    json = JSON.parse(r.stdout);
  } catch {
    // reported below
  }
  return { code: r.status, json, stderr: r.stderr };
}

const stampNs = (t) => BigInt(t.sec) * 1_000_000_000n + BigInt(t.nsec);

function fileReadable(handle, sizeBytes) {
  return {
    size: async () => BigInt(sizeBytes),
    read: async (offset, length) => {
      const buffer = Buffer.alloc(Number(length));
      const { bytesRead } = await handle.read(buffer, 0, buffer.length, Number(offset));
      if (bytesRead !== buffer.length) throw new Error(`short read at ${offset}`);
      return new Uint8Array(buffer.buffer, buffer.byteOffset, buffer.length);
    },
  };
}

async function checkRecording(file, trial, ajv, validators) {
  const structural = spawnSync(process.execPath, [READER, file], { encoding: 'utf8' });
  if (!expect(structural.status === 0, `${file}: mcap_reader_check failed: ${structural.stdout}${structural.stderr}`)) return;
  const handle = await fs.promises.open(file, 'r');
  const received = new Map();
  try {
    const size = (await handle.stat()).size;
    const reader = await McapIndexedReader.Initialize({ readable: fileReadable(handle, size) });
    const topics = [...reader.channelsById.values()].map((c) => c.topic).sort();
    expect(JSON.stringify(topics) === JSON.stringify([...validators.keys()].sort()),
      `${file}: channels ${topics} are not the live stream's`);
    for (const c of reader.channelsById.values()) {
      const schema = reader.schemasById.get(c.schemaId);
      expect(c.messageEncoding === 'json' && schema?.encoding === 'jsonschema',
        `${file}: ${c.topic} is not JSON with a JSON schema`);
    }
    let total = 0;
    for await (const m of reader.readMessages()) {
      ++total;
      const topic = reader.channelsById.get(m.channelId).topic;
      const msg = JSON.parse(new TextDecoder().decode(m.data));
      if (!received.has(topic)) received.set(topic, []);
      received.get(topic).push({ logTime: m.logTime, msg });
    }
    expect(total === trial.recording_messages,
      `${file}: ${total} messages, the trial result says ${trial.recording_messages}`);
  } finally {
    await handle.close();
  }
  for (const [topic, entries] of received) {
    const validate = validators.get(topic);
    let last = -1n;
    for (const { logTime, msg } of entries) {
      if (!expect(validate(msg), `${file}: ${topic} invalid: ${ajv.errorsText(validate.errors)}`)) break;
      if (msg.timestamp) {
        if (!expect(logTime === stampNs(msg.timestamp), `${file}: ${topic} log time is not its stamp`)) break;
      }
      if (!expect(logTime >= last, `${file}: ${topic} log times go back`)) break;
      last = logTime;
    }
  }
  const list = (t) => received.get(t) ?? [];
  const left = new Set(list('/camera/left/image').map((e) => e.logTime));
  const right = new Set(list('/camera/right/image').map((e) => e.logTime));
  expect(left.size >= 5, `${file}: ${left.size} left images`);
  for (const s of left) expect(right.has(s), `${file}: no right image of the left one at ${s}`);
  for (const { logTime } of list('/camera/left/annotations')) {
    expect(left.has(logTime), `${file}: annotations at ${logTime} without their image`);
  }
  expect(list('/needle/pose').length > 0, `${file}: the needle was never tracked`);
  expect(list('/grasp/plan').length > 0, `${file}: no grasp plan`);
  const logs = list('/log').map((e) => e.msg.message);
  expect(logs.some((l) => l.includes('IDLE -> FOLLOWING')), `${file}: no start on /log: ${logs.slice(0, 5)}`);
  say(`${path.basename(file)}: ${trial.recording_messages} messages, ${left.size} frames, ${logs.length} log lines`);
}

async function main() {
  const recorded = evaluate(['--record', args.out]);
  if (!expect(recorded.code === 0 && recorded.json, `evaluate --record exited ${recorded.code}: ${recorded.stderr.slice(-2000)}`)) return;
  const r = recorded.json;
  const modes = [['on', r.trial_results], ['off', r.tool_loop_off.trial_results]];
  expect(r.recordings?.files === 2 * TRIALS && r.recordings?.failed === 0,
    `recordings: ${JSON.stringify(r.recordings)}`);

  const ajv = new Ajv({ strict: false, allErrors: true });
  const channels = JSON.parse(spawnSync(process.execPath, [READER, path.join(args.out, fs.readdirSync(args.out).find((f) => f.endsWith('.mcap')))], { encoding: 'utf8' }).stdout).channels;
  const validators = new Map();
  for (const [topic, c] of Object.entries(channels)) {
    const published = c.schema?.startsWith('foxglove.') ? foxgloveSchemas[c.schema.slice('foxglove.'.length)] : null;
    validators.set(topic, published ? ajv.compile(published) : () => true);
  }
  expect(validators.size === 15, `${validators.size} channels recorded`);
  for (const [mode, trials] of modes) {
    for (const t of trials) {
      const name = `tool_loop_${mode}_trial_0${t.trial}.mcap`;
      if (!expect(t.recording === path.join(args.out, name), `trial ${mode} #${t.trial}: recording ${t.recording}`)) continue;
      if (!expect(fs.existsSync(t.recording), `${t.recording} does not exist`)) continue;
      await checkRecording(t.recording, t, ajv, validators);
    }
  }
  expect(!fs.readdirSync(args.out).some((f) => f.includes('partial')), 'a partial file was left behind');

  // Recording changes no trial.
  const plain = evaluate([]);
  if (expect(plain.code === 0 && plain.json, `evaluate exited ${plain.code}`)) {
    const strip = (trials) => trials.map(({ recording, recording_messages, ...rest }) => rest);
    expect(JSON.stringify(strip(r.trial_results)) === JSON.stringify(plain.json.trial_results),
      'the recorded trials differ from the same trials without --record');
    expect(JSON.stringify(strip(r.tool_loop_off.trial_results)) === JSON.stringify(plain.json.tool_loop_off.trial_results),
      'the recorded tool-loop-off trials differ');
  }

  // A folder that cannot be written: exit 1, code "io", no trial run.
  const blocked = path.join(args.out, 'not-a-folder');
  fs.writeFileSync(blocked, 'a file where the folder should be');
  const bad = evaluate(['--record', path.join(blocked, 'sub')]);
  expect(bad.code === 1 && bad.json?.error?.code === 'io' && bad.json.error.message.includes('--record'),
    `an unwritable --record: exit ${bad.code}, ${JSON.stringify(bad.json)}`);
  expect(!bad.stderr.includes('trial 1/'), 'trials ran before the folder was checked');
}

main().then(() => {
  if (failures.length > 0) {
    console.error(`FAILED: ${failures.length} check(s)`);
    process.exit(1);
  }
  say('ok');
}).catch((e) => {
  console.error(e);
  process.exit(1);
});
