// What the node integration tests share: progress lines and collected failures, JSON-RPC over
// POST /api/rpc with the token, a child process read line by line, and
// bringing the simulated arm back to ENABLED and homed when it is found otherwise (its 30 ms
// watchdog trips when the process is descheduled on a loaded machine: the same recovery as
// api_protocol_test.py's ensure_ready, through the API a user has).

import { spawn } from 'node:child_process';

/// Starts `binary argv…` with its stdout collected line by line and its stderr as text: {child,
/// lines, stderr(), exited (a promise of {code, signal})}.
export function spawnLines(binary, argv) {
  const child = spawn(binary, argv, { stdio: ['ignore', 'pipe', 'pipe'] });
  const lines = [];
  let err = '';
  let buf = '';
  child.stdout.on('data', (d) => {
    buf += d.toString();
    let nl;
    while ((nl = buf.indexOf('\n')) >= 0) {
      lines.push(buf.slice(0, nl));
      buf = buf.slice(nl + 1);
    }
  });
  child.stderr.on('data', (d) => { err += d.toString(); });
  const exited = new Promise((resolve) => child.on('exit', (code, signal) => resolve({ code, signal })));
  return { child, lines, stderr: () => err, exited };
}

/// `say(msg)` prints a line stamped with the seconds since the test started; `expect(ok, what)`
/// records `what` as a failure unless `ok`, and returns `ok`; `failures` holds them.
export function checker() {
  const t0 = Date.now();
  const failures = [];
  const say = (msg) => console.log(`[${((Date.now() - t0) / 1000).toFixed(2)} s] ${msg}`);
  const expect = (ok, what) => {
    if (!ok) failures.push(what);
    return ok;
  };
  return { say, expect, failures };
}

export async function rpc(host, token, method, params = {}) {
  const response = await fetch(`http://${host}/api/rpc`, {
    method: 'POST',
    headers: { 'Content-Type': 'application/json', Authorization: `Bearer ${token}` },
    body: JSON.stringify({ jsonrpc: '2.0', id: 1, method, params }),
  });
  return response.json();
}

export async function status(host) {
  return (await fetch(`http://${host}/api/status`)).json();
}

/// Task IDLE (reset from DONE/ABORTED/FAULT) and the arm ENABLED and homed; `onRecover` is told
/// what was found when anything had to be done. Throws after `timeoutMs`.
export async function ensureReady(host, token, onRecover = () => {}, timeoutMs = 20_000) {
  const deadline = Date.now() + timeoutMs;
  let sentHome = false;
  let told = false;
  for (;;) {
    const st = await status(host);
    const op = st.operating_state;
    if (st.task_state === 'IDLE' && op.state === 'ENABLED' && op.is_homed && !st.robot_stale) return;
    if (!told) {
      onRecover(`found task ${st.task_state}, arm ${op.state} (${op.sub_state}), homed ${op.is_homed}`);
      told = true;
    }
    if (Date.now() > deadline) throw new Error(`the arm could not be made ready: ${JSON.stringify(op)}`);
    if (['DONE', 'ABORTED', 'FAULT'].includes(st.task_state)) await rpc(host, token, 'reset');
    else if (op.state !== 'ENABLED') await rpc(host, token, 'enable');
    else if (!op.is_homed && !op.is_busy && !sentHome) {
      await rpc(host, token, 'home');
      sentHome = true;
    }
    await new Promise((r) => setTimeout(r, 300));
  }
}
