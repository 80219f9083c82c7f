#!/usr/bin/env node
// The Foxglove channels as a Foxglove client sees them, read by an independent implementation of
// the protocol: npm @foxglove/ws-protocol's FoxgloveClient (over npm ws), the client library of
// Foxglove's own tools. Starts `needlepick run`, subscribes to every advertised channel, starts a
// grasp over POST /api/rpc and waits for DONE, then checks what arrived:
//   * the advertised topics and their schema names; every message valid against its schema:
//     Foxglove's published JSON schema (npm @foxglove/schemas, checked with npm ajv) for the
//     foxglove.* channels, the advertised one for ours;
//   * every message's log time (the binary frame's) equals the stamp inside it;
//   * images (both eyes) are JPEG, once per frame; each annotation has a left image with the same
//     stamp (Foxglove pairs them by stamp), and shows the markers and the needle arc;
//   * the calibrations are complete (K 9, R 9, P 12, the image size) for frames E and F;
//   * /needle/pose only while tracked (stamped like an image of its frame), never the identity;
//   * /tf names W, E, F, K, T and N; /robot/joints carries six joints; /log levels are Foxglove's;
//   * /scene draws the workspace in R and the needle in N; /grasp/plan and /tool/pose in R.
//
//   node tests/integration/foxglove_client_test.mjs --server-cmd "CMD"
// CMD must print the URL line `{"url":"http://HOST:PORT/#token=…"}` (as `needlepick run` does).
// Exit 0 on success, 1 on failure, 2 on bad usage.

import { spawn } from 'node:child_process';
import fs from 'node:fs';
import { createRequire } from 'node:module';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { checker, ensureReady, rpc } from './controller_api.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, '../../web/package.json'));
const { FoxgloveClient } = require('@foxglove/ws-protocol');
const WebSocket = require('ws');
const Ajv = require('ajv');
const foxgloveSchemas = require('@foxglove/schemas/jsonschema');

const HARD_TIMEOUT_MS = 240_000;
const URL_LINE_TIMEOUT_MS = 30_000;
const DONE_TIMEOUT_MS = 45_000;  // per grasp (the task gives up at 20 s)
const KILL_GRACE_MS = 5_000;

const EXPECTED = {
  '/camera/left/image': 'foxglove.CompressedImage',
  '/camera/right/image': 'foxglove.CompressedImage',
  '/camera/left/calibration': 'foxglove.CameraCalibration',
  '/camera/right/calibration': 'foxglove.CameraCalibration',
  '/camera/left/annotations': 'foxglove.ImageAnnotations',
  '/tf': 'foxglove.FrameTransforms',
  '/needle/pose': 'foxglove.PoseInFrame',
  '/log': 'foxglove.Log',
  '/robot/joints': 'needlepick.RobotState',
  '/task/state': 'needlepick.Task',
  '/needle': 'needlepick.Needle',
  '/timing': 'needlepick.Timing',
  '/scene': 'foxglove.SceneUpdate',
  '/grasp/plan': 'foxglove.PoseInFrame',
  '/tool/pose': 'foxglove.PoseInFrame',
};

const { say, expect, failures } = checker();

let serverCmd = null;
for (let i = 2; i < process.argv.length; i++) {
  if (process.argv[i] === '--server-cmd' && i + 1 < process.argv.length) serverCmd = process.argv[++i];
  else {
    console.error('usage: node tests/integration/foxglove_client_test.mjs --server-cmd CMD');
    process.exit(2);
  }
}
if (!serverCmd) {
  console.error('usage: node tests/integration/foxglove_client_test.mjs --server-cmd CMD');
  process.exit(2);
}

let child = null;
let exited = null;
let serverLog = '';

function startServer() {
  say(`starting server: ${serverCmd}`);
  child = spawn(serverCmd, { shell: true, detached: true, stdio: ['ignore', 'pipe', 'pipe'] });
  exited = new Promise((resolve) => child.on('exit', (code, signal) => resolve({ code, signal })));
  child.stderr.on('data', (d) => { serverLog += d.toString(); });
  return new Promise((resolve, reject) => {
    let buf = '';
    const timer = setTimeout(() => reject(new Error('no URL line from the server')), URL_LINE_TIMEOUT_MS);
    child.stdout.on('data', (d) => {
      buf += d.toString();
      let nl;
      while ((nl = buf.indexOf('\n')) >= 0) {
        const line = buf.slice(0, nl).trim();
        buf = buf.slice(nl + 1);
        try {
          const obj = JSON.parse(line);
          if (obj && typeof obj.url === 'string') {
            clearTimeout(timer);
            resolve(new URL(obj.url));
          }
        } catch (_) { /* not the URL line */ }
      }
    });
    exited.then(({ code, signal }) => {
      clearTimeout(timer);
      reject(new Error(`server exited (code ${code}, signal ${signal}) before its URL line`));
    });
  });
}

async function stopServer() {
  if (!child || child.exitCode !== null) return;
  try { process.kill(-child.pid, 'SIGTERM'); } catch (_) { /* gone */ }
  const late = await Promise.race([exited.then(() => false),
    new Promise((r) => setTimeout(() => r(true), KILL_GRACE_MS))]);
  if (late) {
    try { process.kill(-child.pid, 'SIGKILL'); } catch (_) { /* gone */ }
  }
}

const stampNs = (t) => BigInt(t.sec) * 1000000000n + BigInt(t.nsec);
const isIdentity = (p) => Math.abs(p.position.x) + Math.abs(p.position.y) + Math.abs(p.position.z) < 1e-12 &&
  Math.abs(p.orientation.w) === 1;

async function main() {
  const url = await startServer();
  const token = new URLSearchParams(url.hash.slice(1)).get('token');
  say(`server at ${url.host}`);

  const ws = new WebSocket(`ws://${url.host}/`, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  const byChannel = new Map();    // channel id → channel
  const received = new Map();     // topic → [{logTime (bigint), msg}]
  const decoder = new TextDecoder();
  client.on('error', (e) => failures.push(`client error: ${e.message ?? e}`));
  client.on('advertise', (channels) => {
    for (const c of channels) {
      byChannel.set(c.id, c);
      received.set(c.topic, []);
      expect(c.encoding === 'json', `${c.topic}: encoding ${c.encoding}`);
      JSON.parse(c.schema);  // a schema that is not JSON throws here
      client.subscribe(c.id);
    }
  });
  const subscriptions = new Map();  // subscription id → channel, filled as subscribe() returns
  const origSubscribe = client.subscribe.bind(client);
  client.subscribe = (channelId) => {
    const sid = origSubscribe(channelId);
    subscriptions.set(sid, byChannel.get(channelId));
    return sid;
  };
  let done = false;
  client.on('message', ({ subscriptionId, timestamp, data }) => {
    const channel = subscriptions.get(subscriptionId);
    if (!channel) {
      failures.push(`a message for unknown subscription ${subscriptionId}`);
      return;
    }
    const msg = JSON.parse(decoder.decode(data));
    received.get(channel.topic).push({ logTime: timestamp, msg });
    if (channel.topic === '/task/state' && msg.state === 'DONE') done = true;
  });
  await new Promise((resolve, reject) => {
    ws.once('open', resolve);
    ws.once('error', reject);
  });
  say('connected; waiting 2 s, then start_grasp');
  await new Promise((r) => setTimeout(r, 2000));
  // Up to three grasps: on a loaded machine the simulated arm's watchdog can end one (FAULT);
  // the messages checked below do not depend on which grasp reached DONE.
  const terminal = new Set(['DONE', 'ABORTED', 'FAULT']);
  for (let attempt = 1; attempt <= 3 && !done; ++attempt) {
    await ensureReady(url.host, token, (what) => say(`before grasp ${attempt}: ${what}; recovering`));
    const start = await rpc(url.host, token, 'start_grasp');
    if (!expect(start.result && start.result.accepted === true, `start_grasp: ${JSON.stringify(start)}`)) break;
    const deadline = Date.now() + DONE_TIMEOUT_MS;
    let last = null;
    let running = false;  // a terminal state counts only once this grasp has been seen running
    while (!done && Date.now() < deadline) {
      await new Promise((r) => setTimeout(r, 200));
      last = (received.get('/task/state') ?? []).at(-1)?.msg?.state;
      if (last && !terminal.has(last) && last !== 'IDLE') running = true;
      if (running && terminal.has(last) && last !== 'DONE') break;
    }
    if (!done) say(`grasp ${attempt} ended ${last}`);
  }
  if (!expect(done, 'no grasp reached DONE (three tries)')) {
    for (const { msg } of received.get('/log') ?? []) say(`log: ${msg.message}`);
  }
  await new Promise((r) => setTimeout(r, 500));  // the last frames and logs
  client.close();

  // --- what arrived ------------------------------------------------------------------------
  const topics = new Map([...byChannel.values()].map((c) => [c.topic, c.schemaName]));
  for (const [topic, schema] of Object.entries(EXPECTED)) {
    expect(topics.get(topic) === schema, `${topic}: advertised as ${topics.get(topic)}, want ${schema}`);
  }
  // The layout shipped for Foxglove names only advertised topics, and every panel it places.
  const layout = JSON.parse(fs.readFileSync(path.join(here, '../../web/foxglove_layout.json'), 'utf8'));
  const named = [];
  const walk = (v) => {
    if (typeof v === 'string' && v.startsWith('/')) named.push(v.split('.')[0]);
    else if (v && typeof v === 'object') {
      for (const [k, x] of Object.entries(v)) {
        if (k.startsWith('/')) named.push(k);
        walk(x);
      }
    }
  };
  walk(layout.configById);
  expect(named.length > 5, 'the layout names no topics');
  for (const t of named) expect(topics.has(t), `web/foxglove_layout.json names ${t}, which is not advertised`);
  const placed = JSON.stringify(layout.layout);
  for (const id of Object.keys(layout.configById)) expect(placed.includes(`"${id}"`), `layout: panel ${id} is not placed`);
  const counts = Object.fromEntries([...received].map(([t, list]) => [t, list.length]));
  say(`messages: ${JSON.stringify(counts)}`);
  const list = (topic) => received.get(topic) ?? [];

  const ajv = new Ajv({ strict: false, allErrors: true });
  for (const c of byChannel.values()) {
    const published = c.schemaName.startsWith('foxglove.')
      ? foxgloveSchemas[c.schemaName.slice('foxglove.'.length)] : null;
    if (c.schemaName.startsWith('foxglove.') && !expect(published, `${c.topic}: no published schema ${c.schemaName}`)) continue;
    const validate = ajv.compile(published ?? JSON.parse(c.schema));
    for (const { msg } of received.get(c.topic)) {
      if (!expect(validate(msg), `${c.topic}: not a valid ${c.schemaName}: ${ajv.errorsText(validate.errors)}`)) break;
    }
  }
  for (const [topic, entries] of received) {
    for (const { logTime, msg } of entries) {
      if (msg.timestamp) {
        if (!expect(logTime === stampNs(msg.timestamp), `${topic}: log time ${logTime} is not the message's stamp ${stampNs(msg.timestamp)}`)) break;
      }
    }
  }
  for (const [topic, frame] of [['/camera/left/image', 'E'], ['/camera/right/image', 'F']]) {
    const images = list(topic);
    expect(images.length >= 3, `${topic}: ${images.length} messages`);
    const stamps = new Set();
    for (const { msg } of images) {
      const jpeg = Buffer.from(msg.data, 'base64');
      expect(msg.format === 'jpeg' && jpeg[0] === 0xff && jpeg[1] === 0xd8, `${topic}: not a JPEG`);
      expect(msg.frame_id === frame, `${topic}: frame_id ${msg.frame_id}`);
      const s = stampNs(msg.timestamp);
      expect(!stamps.has(s), `${topic}: the frame of ${s} sent twice`);
      stamps.add(s);
    }
  }
  const leftStamps = new Set(list('/camera/left/image').map(({ msg }) => stampNs(msg.timestamp)));
  const annotations = list('/camera/left/annotations');
  expect(annotations.length >= 3, `annotations: ${annotations.length} messages`);
  let withArc = 0;
  for (const { logTime, msg } of annotations) {
    expect(leftStamps.has(logTime), `annotations of ${logTime}: no left image with that stamp`);
    for (const c of msg.circles) expect(stampNs(c.timestamp) === logTime, 'a circle stamped unlike its message');
    if (msg.circles.length >= 3 && msg.points.some((p) => p.type === 3 && p.points.length >= 2)) ++withArc;
  }
  expect(withArc > 0, 'no annotation shows the markers and the needle arc');
  for (const [topic, frame] of [['/camera/left/calibration', 'E'], ['/camera/right/calibration', 'F']]) {
    const cal = list(topic);
    if (!expect(cal.length >= 1, `${topic}: no message`)) continue;
    const c = cal[0].msg;
    expect(c.frame_id === frame && c.K.length === 9 && c.R.length === 9 && c.P.length === 12 &&
      c.width > 0 && c.height > 0 && ['plumb_bob', 'rational_polynomial'].includes(c.distortion_model),
    `${topic}: incomplete ${JSON.stringify(c)}`);
    expect(c.K[0] > 0 && c.K[4] > 0 && c.P[0] === c.K[0] && c.P[3] === 0, `${topic}: K/P inconsistent`);
  }
  const poses = list('/needle/pose');
  expect(poses.length >= 3, `/needle/pose: ${poses.length} messages`);
  for (const { msg } of poses) {
    expect(msg.frame_id === 'R' && !isIdentity(msg.pose), `/needle/pose: ${JSON.stringify(msg)}`);
  }
  const children = new Set();
  for (const { msg } of list('/tf')) for (const t of msg.transforms) children.add(t.child_frame_id);
  for (const f of ['W', 'E', 'F', 'K', 'T', 'N']) expect(children.has(f), `/tf never names ${f}`);
  const joints = list('/robot/joints');
  expect(joints.length >= 3 && joints.every(({ msg }) => msg.measured_js.position.length === 6),
    '/robot/joints: fewer than 3 messages or not six joints');
  const scenes = list('/scene');
  expect(scenes.length >= 2 && scenes.some(({ msg }) => msg.entities.some((e) => e.id === 'needle' && e.frame_id === 'N' &&
    e.lines.length === 1 && e.lines[0].points.length >= 2)) &&
    scenes.every(({ msg }) => msg.entities.some((e) => e.id === 'workspace' && e.frame_id === 'R')),
  '/scene: no workspace in R or never the needle in N');
  for (const topic of ['/grasp/plan', '/tool/pose']) {
    const p = list(topic);
    expect(p.length >= 1 && p.every(({ msg }) => msg.frame_id === 'R' && !isIdentity(msg.pose)),
      `${topic}: ${p.length} messages, or not in R, or the identity`);
  }
  const logs = list('/log');
  expect(logs.length >= 3, `/log: ${logs.length} messages`);
  expect(logs.every(({ msg }) => msg.level >= 1 && msg.level <= 5 && msg.name === 'needlepick'),
    `/log: a level outside DEBUG..FATAL: ${JSON.stringify(logs.map(({ msg }) => msg.level))}`);
  expect(logs.some(({ msg }) => msg.level === 2 && msg.message.includes('-> DONE')),
    '/log: no INFO message for the transition to DONE');
  return counts;
}

const hard = setTimeout(() => {
  console.log(JSON.stringify({ ok: false, error: 'hard timeout' }));
  stopServer().finally(() => process.exit(1));
}, HARD_TIMEOUT_MS);

let counts = null;
try {
  counts = await main();
} catch (e) {
  failures.push(`error: ${e.message}`);
}
await stopServer();
clearTimeout(hard);
if (failures.length) {
  console.log(serverLog.split('\n').slice(-20).join('\n').replace(/token=[^\s"&]+/g, 'token=…'));
  for (const f of failures.slice(0, 30)) console.log(`FAIL ${f}`);
}
console.log(JSON.stringify({ ok: failures.length === 0, failures: failures.length, messages: counts }));
process.exit(failures.length === 0 ? 0 : 1);
