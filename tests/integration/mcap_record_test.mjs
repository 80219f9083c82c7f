#!/usr/bin/env node
// `needlepick run --record FILE.mcap` as a user records a grasp: start the controller recording,
// start a grasp over POST /api/rpc, stop the controller with SIGTERM in the middle of it, and read
// the file back with an independent reader (npm @mcap/core, through mcap_reader_check.mjs): it
// must open with its summary and index, hold every Foxglove channel with its JSON schema, the
// message counts `run` reported in its last line (what it wrote; drops are counted there), and
// monotonic log times per channel. Then a path that cannot be written: `run` exits 1 naming it.
//
//   node tests/integration/mcap_record_test.mjs --binary PATH/needlepick --out DIR
// Exit 0 on success, 1 on failure, 2 on bad usage.

import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { checker, ensureReady, rpc, spawnLines } from './controller_api.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const READER = path.join(here, 'mcap_reader_check.mjs');
const URL_LINE_TIMEOUT_MS = 30_000;
const EXIT_TIMEOUT_MS = 15_000;
const RECORD_MS = 4_000;  // into the grasp (it takes 3-4 s on the simulated arm)
const CHANNELS = 15;      // every Foxglove channel

const { say, expect, failures } = checker();

const args = { binary: null, out: null };
for (let i = 2; i < process.argv.length; i++) {
  const a = process.argv[i];
  if (a === '--binary' && i + 1 < process.argv.length) args.binary = process.argv[++i];
  else if (a === '--out' && i + 1 < process.argv.length) args.out = process.argv[++i];
  else {
    console.error('usage: node tests/integration/mcap_record_test.mjs --binary NEEDLEPICK --out DIR');
    process.exit(2);
  }
}
if (!args.binary || !args.out) {
  console.error('usage: node tests/integration/mcap_record_test.mjs --binary NEEDLEPICK --out DIR');
  process.exit(2);
}
fs.mkdirSync(args.out, { recursive: true });

const run = (argv) => spawnLines(args.binary, argv);

async function waitFor(pred, ms, what) {
  const end = Date.now() + ms;
  while (Date.now() < end) {
    const v = pred();
    if (v) return v;
    await new Promise((r) => setTimeout(r, 50));
  }
  throw new Error(`timed out waiting for ${what}`);
}

const parse = (line) => { try { return JSON.parse(line); } catch (_) { return null; } };

async function recordGrasp() {
  const file = path.join(args.out, 'grasp.mcap');
  fs.rmSync(file, { force: true });
  const p = run(['run', '--listen', '127.0.0.1:0', '--record', file]);
  try {
    const urlLine = await waitFor(() => p.lines.map(parse).find((o) => o && o.url), URL_LINE_TIMEOUT_MS,
      'the URL line');
    const url = new URL(urlLine.url);
    const token = new URLSearchParams(url.hash.slice(1)).get('token');
    await ensureReady(url.host, token, (what) => say(`before the grasp: ${what}; recovering`));
    const started = await rpc(url.host, token, 'start_grasp');
    expect(started.result && started.result.accepted, `start_grasp: ${JSON.stringify(started)}`);
    await new Promise((r) => setTimeout(r, RECORD_MS));
    const status = await (await fetch(`http://${url.host}/api/status`)).json();
    const recording = status.result ? status.result.recording : status.recording;
    expect(recording && recording.path === file && recording.error === null,
      `status.recording: ${JSON.stringify(recording)}`);
    say(`SIGTERM in state ${status.result ? status.result.task_state : status.task_state}`);
    p.child.kill('SIGTERM');
    const exit = await Promise.race([p.exited, new Promise((r) => setTimeout(() => r(null), EXIT_TIMEOUT_MS))]);
    if (!expect(exit && exit.code === 0, `run exit after SIGTERM: ${JSON.stringify(exit)}`)) {
      p.child.kill('SIGKILL');
      return null;
    }
  } catch (e) {
    p.child.kill('SIGKILL');
    throw e;
  }
  const last = parse(p.lines[p.lines.length - 1] ?? '');
  if (!expect(last && last.recording, `run's last line is not the recording: ${p.lines.at(-1)}`)) return null;
  const rec = last.recording;
  say(`recorded ${rec.messages} messages (${rec.dropped} dropped), ${rec.bytes} bytes`);
  expect(rec.error === null, `recording error: ${rec.error}`);
  expect(rec.queued === rec.messages, `queued ${rec.queued} but wrote ${rec.messages}`);
  expect(Object.keys(rec.by_topic).length === CHANNELS, `by_topic has ${Object.keys(rec.by_topic).length} channels`);
  expect(fs.statSync(file).size === rec.bytes, `file size ${fs.statSync(file).size}, reported ${rec.bytes}`);
  return { file, rec };
}

function readBack({ file, rec }) {
  const expectFile = path.join(args.out, 'expected_counts.json');
  fs.writeFileSync(expectFile, JSON.stringify(rec.by_topic));
  const r = spawnSync(process.execPath, [READER, file, '--expect-json', expectFile], { encoding: 'utf8' });
  const out = r.stdout.trim().split('\n').map(parse).filter(Boolean).at(-1);
  if (!expect(r.status === 0 && out && out.ok, `mcap_reader_check: exit ${r.status}: ${r.stdout}${r.stderr}`)) return;
  const channels = Object.entries(out.channels);
  expect(channels.length === CHANNELS, `the file has ${channels.length} channels`);
  for (const [topic, c] of channels) {
    expect(c.encoding === 'json', `${topic}: message encoding ${c.encoding}`);
    expect(c.monotonic, `${topic}: log times not monotonic`);
  }
  for (const topic of ['/camera/left/image', '/camera/left/annotations', '/robot/joints', '/tf', '/log', '/needle/pose']) {
    expect(out.channels[topic] && out.channels[topic].messages > 0, `${topic}: no message recorded`);
  }
  say(`read back: ${out.chunks} chunks, ${JSON.stringify(out.statistics)}`);
}

async function unwritable() {
  const p = run(['run', '--listen', '127.0.0.1:0', '--record', '/nonexistent-dir/x.mcap']);
  const exit = await Promise.race([p.exited, new Promise((r) => setTimeout(() => r(null), EXIT_TIMEOUT_MS))]);
  if (!exit) p.child.kill('SIGKILL');
  const err = parse(p.lines.at(-1) ?? '');
  expect(exit && exit.code === 1, `unwritable --record: exit ${JSON.stringify(exit)}`);
  expect(err && err.error && err.error.code === 'io' && err.error.message.includes('/nonexistent-dir/x.mcap'),
    `unwritable --record: ${p.lines.at(-1)} ${p.stderr()}`);
}

try {
  const recorded = await recordGrasp();
  if (recorded) readBack(recorded);
  await unwritable();
} catch (e) {
  failures.push(`error: ${e.message}`);
}
for (const f of failures) console.log(`FAIL ${f}`);
console.log(JSON.stringify({ ok: failures.length === 0, failures: failures.length }));
process.exit(failures.length === 0 ? 0 : 1);
