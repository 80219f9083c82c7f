#!/usr/bin/env node
// End-to-end test of the status page: open it in headless Chromium, enable (and home) the robot
// if needed, press Start grasp and wait for the task to reach DONE. If the arm itself drops out
// of ENABLED during the grasp (the simulated arm's watchdog on a starved machine), Reset and try
// again, up to three grasps; a task that fails with the arm ENABLED fails the test.
//
//   node tests/browser/status_page_test.mjs --server-cmd "CMD" [--out DIR]
//   node tests/browser/status_page_test.mjs --url "http://HOST:PORT/#token=TOKEN" [--out DIR]
//
// With --server-cmd the command is started in its own process group; the first stdout line that
// is a JSON object with "url" (what `needlepick run` prints once serving) gives the page to open.
// The server is always stopped at the end: SIGTERM, then SIGKILL after 5 s.
// Writes status_page_start.png, status_page.png (at DONE) or failure.png, and server.log to DIR.
// Exit 0 on success, 1 on failure, 2 on bad usage. The last stdout line is a JSON summary.

import { spawn } from 'node:child_process';
import { createRequire } from 'node:module';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const webDir = path.resolve(here, '../../web');
const require = createRequire(path.join(webDir, 'package.json'));

const HARD_TIMEOUT_MS = 150_000;
const URL_LINE_TIMEOUT_MS = 30_000;
const CONNECT_TIMEOUT_MS = 20_000;
const ENABLE_TIMEOUT_MS = 30_000;
const HOME_TIMEOUT_MS = 60_000;
const DONE_TIMEOUT_MS = 90_000;
const KILL_GRACE_MS = 5_000;

function parseArgs(argv) {
  const args = { out: 'out/browser', url: null, serverCmd: null, chromium: '/usr/bin/chromium' };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    const next = () => {
      if (i + 1 >= argv.length) usage(`${a} needs a value`);
      return argv[++i];
    };
    if (a === '--server-cmd') args.serverCmd = next();
    else if (a === '--url') args.url = next();
    else if (a === '--out') args.out = next();
    else if (a === '--chromium') args.chromium = next();
    else if (a === '-h' || a === '--help') usage();
    else usage(`unknown argument ${a}`);
  }
  if (!args.url === !args.serverCmd) usage('give exactly one of --server-cmd and --url');
  return args;
}

function usage(problem) {
  if (problem) console.error(`status_page_test: ${problem}`);
  console.error('usage: node tests/browser/status_page_test.mjs (--server-cmd CMD | --url URL) [--out DIR] [--chromium PATH]');
  process.exit(problem ? 2 : 0);
}

const t0 = Date.now();
const elapsed = () => ((Date.now() - t0) / 1000).toFixed(2);
const say = (msg) => console.log(`[${elapsed()} s] ${msg}`);

const args = parseArgs(process.argv.slice(2));
fs.mkdirSync(args.out, { recursive: true });

let server = null;       // { child, exited: Promise, log: fs.WriteStream }
let browser = null;
let page = null;
const states = [];       // [{state, t}] each change of #task-state
const consoleErrors = [];
const pageErrors = [];
let startedAt = null;
let outcome = null;      // from the page's task_finished event, when the server sends one
let finished = false;

// --- the server ------------------------------------------------------------------------------

function startServer(cmd) {
  say(`starting server: ${cmd}`);
  const log = fs.createWriteStream(path.join(args.out, 'server.log'));
  const child = spawn(cmd, { shell: true, detached: true, stdio: ['ignore', 'pipe', 'pipe'] });
  const exited = new Promise((resolve) => child.on('exit', (code, signal) => resolve({ code, signal })));
  server = { child, exited, log, done: false };
  exited.then(() => { server.done = true; });
  child.stderr.on('data', (d) => log.write(d));
  return new Promise((resolve, reject) => {
    let buf = '';
    let found = false;
    const timer = setTimeout(() => reject(new Error(`server printed no {"url":…} line within ${URL_LINE_TIMEOUT_MS / 1000} s`)), URL_LINE_TIMEOUT_MS);
    child.stdout.on('data', (d) => {
      log.write(d);
      if (found) return;
      buf += d.toString();
      let nl;
      while (!found && (nl = buf.indexOf('\n')) >= 0) {
        const line = buf.slice(0, nl).trim();
        buf = buf.slice(nl + 1);
        if (!line.startsWith('{')) continue;
        try {
          const obj = JSON.parse(line);
          if (obj && typeof obj.url === 'string') {
            found = true;
            clearTimeout(timer);
            resolve(obj.url);
          }
        } catch (_) { /* not the URL line */ }
      }
    });
    exited.then(({ code, signal }) => {
      clearTimeout(timer);
      if (!found) reject(new Error(`server exited (code ${code}, signal ${signal}) before printing its URL`));
    });
    child.on('error', (err) => { clearTimeout(timer); reject(err); });
  });
}

async function stopServer() {
  if (!server || server.done) return;
  const group = -server.child.pid;
  const signalGroup = (sig) => {
    try { process.kill(group, sig); } catch (_) { try { server.child.kill(sig); } catch (_) { /* gone */ } }
  };
  signalGroup('SIGTERM');
  const killed = await Promise.race([
    server.exited.then(() => false),
    new Promise((r) => setTimeout(() => r(true), KILL_GRACE_MS)),
  ]);
  if (killed) {
    say('server still running 5 s after SIGTERM: SIGKILL');
    signalGroup('SIGKILL');
    await Promise.race([server.exited, new Promise((r) => setTimeout(r, 2000))]);
  } else {
    // The shell may have exited while a child it started lingers in the group.
    try { process.kill(group, 0); signalGroup('SIGKILL'); } catch (_) { /* group gone */ }
  }
}

function serverLogTail(lines = 30) {
  try {
    const text = fs.readFileSync(path.join(args.out, 'server.log'), 'utf8');
    return text.trimEnd().split('\n').slice(-lines).join('\n').replace(/token=[^\s"&]+/g, 'token=…').replace(/("token":\s*")[^"]*/g, '$1…');
  } catch (_) {
    return '';
  }
}

// --- the page --------------------------------------------------------------------------------

async function text(selector) {
  return (await page.locator(selector).textContent({ timeout: 5000 }))?.trim() ?? '';
}

async function robotState() {
  return page.evaluate(() => {
    const el = document.getElementById('op-state');
    return el ? { state: el.dataset.state, homed: el.dataset.homed, busy: el.dataset.busy } : null;
  });
}

async function waitFor(what, timeoutMs, fn) {
  const until = Date.now() + timeoutMs;
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() > until) throw new Error(`timed out after ${timeoutMs / 1000} s waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

async function clickButton(id) {
  const b = page.locator(`#${id}`);
  await waitFor(`#${id} to be enabled`, 10_000, async () => b.isEnabled());
  say(`click #${id}`);
  await b.click();
}

async function run() {
  const url = args.url ?? await startServer(args.serverCmd);
  say(`page URL: ${url.replace(/token=[^&]*/, 'token=…')}`);
  if (!/[#&]token=/.test(url)) say('warning: the URL has no #token=…; the command buttons will stay disabled');

  const { chromium } = require('playwright-core');
  browser = await chromium.launch({
    executablePath: args.chromium,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-background-networking'],
  });
  const context = await browser.newContext({ viewport: { width: 1400, height: 900 } });
  page = await context.newPage();
  page.on('console', (msg) => {
    if (msg.type() === 'error') consoleErrors.push(msg.text());
  });
  page.on('pageerror', (err) => pageErrors.push(String(err && err.stack ? err.stack : err)));

  // Every change of #task-state, timestamped in the page as it happens, so short states count.
  await page.exposeFunction('__npStateChanged', (state) => {
    const last = states.length ? states[states.length - 1].state : null;
    if (state === last || !/^[A-Z_]+$/.test(state)) return;  // skip repeats and the "—" placeholder
    states.push({ state, t: Number(elapsed()) });
    say(`task state: ${state}`);
  });
  await page.addInitScript(() => {
    document.addEventListener('DOMContentLoaded', () => {
      const el = document.getElementById('task-state');
      if (!el) return;
      const report = () => window.__npStateChanged(el.textContent.trim());
      new MutationObserver(report).observe(el, { childList: true, characterData: true, subtree: true });
      report();
    });
  });

  await page.goto(url, { waitUntil: 'load', timeout: 30_000 });
  await waitFor('the connection indicator to show "connected"', CONNECT_TIMEOUT_MS,
    async () => (await page.locator('#conn-state').getAttribute('data-state')) === 'connected');
  say('page connected');
  await waitFor('the task state to be shown', 10_000, async () => /^[A-Z]+$/.test(await text('#task-state')));
  await waitFor('the robot operating state to be shown', 10_000, async () => Boolean((await robotState())?.state));
  await page.waitForTimeout(500);  // let the first telemetry draw before the screenshot
  await page.screenshot({ path: path.join(args.out, 'status_page_start.png') });

  // Up to three grasps: only when the arm itself left ENABLED (the simulated arm's 30 ms
  // watchdog trips when a loaded machine starves the control thread) is the task reset and the
  // grasp tried again; a task that fails with the arm still ENABLED fails the test at once.
  for (let attempt = 1; ; ++attempt) {
    let rs = await robotState();
    say(`robot: ${JSON.stringify(rs)}`);
    if (rs.state !== 'ENABLED') {
      await clickButton('btn-enable');
      rs = await waitFor('the robot to be ENABLED', ENABLE_TIMEOUT_MS, async () => {
        const r = await robotState();
        return r.state === 'ENABLED' && r.busy !== 'true' ? r : null;
      });
      say(`robot: ${JSON.stringify(rs)}`);
    }
    if (rs.homed === 'false') {
      await clickButton('btn-home');
      rs = await waitFor('the robot to be homed', HOME_TIMEOUT_MS, async () => {
        const r = await robotState();
        return r.homed === 'true' && r.busy !== 'true' ? r : null;
      });
      say(`robot: ${JSON.stringify(rs)}`);
    }

    const before = await text('#task-state');
    if (before !== 'IDLE') say(`warning: task is ${before}, not IDLE, before Start grasp`);
    await clickButton('btn-start');
    startedAt = Date.now();
    let ended = null;
    await waitFor('#task-state to read DONE', DONE_TIMEOUT_MS, async () => {
      const s = await text('#task-state');
      if (s === 'ABORTED' || s === 'FAULT') ended = s;
      return s === 'DONE' || ended !== null;
    });
    if (ended === null) break;
    const arm = await robotState();
    if (arm.state === 'ENABLED' || attempt >= 3) {
      throw new Error(`task ended ${ended}, not DONE (arm ${arm.state}, attempt ${attempt})`);
    }
    say(`attempt ${attempt}: task ${ended} with the arm ${arm.state} (its watchdog): reset, again`);
    await clickButton('btn-reset');
    await waitFor('the task to be IDLE after reset', 10_000,
      async () => (await text('#task-state')) === 'IDLE');
  }
  const secondsToDone = (Date.now() - startedAt) / 1000;
  say(`DONE ${secondsToDone.toFixed(2)} s after Start grasp`);
  // DONE alone does not say the needle is in the jaw: the task_finished event does.
  outcome = await waitFor('the task_finished outcome', 3000,
    async () => page.locator('#task-state').getAttribute('data-outcome')).catch(() => null);
  say(`outcome: ${outcome ?? '(no task_finished event seen)'}`);
  await page.waitForTimeout(300);
  await page.screenshot({ path: path.join(args.out, 'status_page.png') });
  if (pageErrors.length) throw new Error(`the page threw ${pageErrors.length} uncaught error(s)`);
  if (outcome && outcome !== 'grasped') throw new Error(`task reached DONE with outcome "${outcome}", not "grasped"`);
  const bugs = consoleErrors.filter((e) => e.startsWith('[needlepick]'));
  if (bugs.length) throw new Error(`the page reported ${bugs.length} handler error(s)`);
  return secondsToDone;
}

async function cleanup() {
  if (browser) await browser.close().catch(() => {});
  await stopServer().catch((err) => say(`stopping the server failed: ${err}`));
  if (server) await new Promise((r) => server.log.end(r));
}

async function fail(err) {
  if (finished) return;
  finished = true;
  console.log(`FAIL: ${err && err.message ? err.message : err}`);
  if (page) {
    await page.screenshot({ path: path.join(args.out, 'failure.png'), timeout: 10_000 })
      .then(() => say(`screenshot: ${path.join(args.out, 'failure.png')}`))
      .catch((e) => say(`no failure screenshot: ${e.message}`));
    const log = await page.evaluate(() => [...document.querySelectorAll('#event-log li')].slice(0, 15)
      .map((li) => [...li.children].map((c) => c.textContent).join('  '))).catch(() => []);
    if (log.length) console.log(`page event log (newest first):\n  ${log.join('\n  ')}`);
  }
  if (pageErrors.length) console.log(`uncaught page errors:\n  ${pageErrors.join('\n  ')}`);
  if (consoleErrors.length) console.log(`console errors:\n  ${consoleErrors.slice(-20).join('\n  ')}`);
  console.log(`last states: ${states.slice(-10).map((s) => `${s.state}@${s.t}s`).join(' → ') || '(none)'}`);
  const tail = serverLogTail();
  if (tail) console.log(`server log (tail):\n${tail}`);
  await cleanup();
  console.log(JSON.stringify({ ok: false, error: String(err && err.message ? err.message : err), outcome, states: states.map((s) => s.state) }));
  process.exit(1);
}

const hardTimer = setTimeout(() => fail(new Error(`hard timeout of ${HARD_TIMEOUT_MS / 1000} s`)), HARD_TIMEOUT_MS);
for (const sig of ['SIGINT', 'SIGTERM']) process.on(sig, () => fail(new Error(`interrupted by ${sig}`)));

try {
  const secondsToDone = await run();
  if (!finished) {
    finished = true;
    clearTimeout(hardTimer);
    if (consoleErrors.length) console.log(`console errors (not fatal):\n  ${consoleErrors.join('\n  ')}`);
    await cleanup();
    console.log(JSON.stringify({ ok: true, seconds_to_done: Number(secondsToDone.toFixed(2)), outcome, states: states.map((s) => s.state) }));
    process.exit(0);
  }
} catch (err) {
  await fail(err);
}
