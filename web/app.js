// needlepick status page: talks JSON-RPC 2.0 over /ws, shows the task, the
// cameras, a 3D view of frame R, live plots, pipeline timing and the event log.
//
// Every payload field is optional: the server may omit any of them, so every read goes through
// the guards below and a malformed message never stops the page.


// --- small guards ----------------------------------------------------------------------------

const isNum = (v) => typeof v === 'number' && Number.isFinite(v);
const isObj = (v) => v !== null && typeof v === 'object' && !Array.isArray(v);
const isStr = (v) => typeof v === 'string';
/** [x, y, z] of finite numbers, or null. */
const vec3 = (v) => (Array.isArray(v) && v.length >= 3 && isNum(v[0]) && isNum(v[1]) && isNum(v[2]) ? [v[0], v[1], v[2]] : null);
/** A point of the 3D view: vec3 within 5 m of R (anything farther is a bad value, not the robot). */
const vec3m = (v) => { const p = vec3(v); return p && Math.hypot(...p) < 5 ? p : null; };
/** [x, y] of finite numbers, or null. */
const vec2 = (v) => (Array.isArray(v) && v.length >= 2 && isNum(v[0]) && isNum(v[1]) ? [v[0], v[1]] : null);
const arr = (v) => (Array.isArray(v) ? v : []);
const fmt = (v, digits = 1) => (isNum(v) ? v.toFixed(digits) : '—');
const $ = (id) => document.getElementById(id);

function wallClock(date = new Date()) {
  const p = (n, w = 2) => String(n).padStart(w, '0');
  return `${p(date.getHours())}:${p(date.getMinutes())}:${p(date.getSeconds())}.${p(date.getMilliseconds(), 3)}`;
}

/** Reports a bug in this page without stopping it; the browser test treats these as failures. */
function reportBug(where, err) {
  console.error(`[needlepick] handler error in ${where}:`, err);
}

const TASK_STATES = ['IDLE', 'FOLLOWING', 'APPROACHING', 'GRASPING', 'RETURNING', 'DONE', 'ABORTED', 'FAULT'];
const ACTIVE_STATES = new Set(['FOLLOWING', 'APPROACHING', 'GRASPING', 'RETURNING']);
const FINISHED_STATES = new Set(['DONE', 'ABORTED', 'FAULT']);
const MARKER_NAMES = ['tip', 'middle', 'tail'];
const RPC_ERRORS = {
  '-32700': 'parse error',
  '-32600': 'invalid request',
  '-32601': 'method not found',
  '-32602': 'invalid parameters',
  '-32001': 'unauthorized (token missing or wrong)',
  '-32002': 'not allowed in the current state',
  '-32003': 'refused for safety',
};
const METHOD_LABELS = {
  start_grasp: 'Start grasp', abort: 'Abort', home: 'Home', enable: 'Enable', disable: 'Disable', reset: 'Reset',
};
const STALE_AFTER_MS = 1000;
const PLOT_WINDOW_S = 20;
const LOG_CAP = 500;

// --- page state ------------------------------------------------------------------------------

const S = {
  conn: 'connecting',          // connecting | connected | reconnecting
  reconnectAt: 0,              // performance.now() of the next attempt
  attempt: 0,
  token: tokenFromHash(),
  authenticated: false,        // the server accepted our token on this connection
  authRejected: false,
  authUnverified: false,       // server has no `authenticate`; we send the token anyway
  controller: null,            // bool from the server, or null when unknown
  backend: null,
  taskState: null,
  phase: null,
  lastStateEventStamp: -Infinity,
  visited: new Set(),
  lastOutcome: null,
  op: { state: null, is_homed: null, is_busy: null },
  needleState: null,
  robotStale: false,
  lastTelemetryAt: null,       // performance.now() of the last telemetry message
  lastMessageAt: 0,
};

function tokenFromHash() {
  try {
    const t = new URLSearchParams(location.hash.replace(/^#/, '')).get('token');
    return t && t.trim() ? t.trim() : null;
  } catch (_) {
    return null;
  }
}

// --- toasts and the event log ----------------------------------------------------------------

function toast(message, kind = 'error') {
  const box = $('toasts');
  const div = document.createElement('div');
  div.className = `toast ${kind}`;
  div.textContent = message;
  box.appendChild(div);
  while (box.children.length > 4) box.firstChild.remove();
  setTimeout(() => div.remove(), kind === 'error' ? 8000 : 4000);
}

const logList = $('event-log');
/** level: info | warn | error | state | good | client */
function addLog(kind, level, message) {
  const li = document.createElement('li');
  li.className = `lv-${level}`;
  const time = document.createElement('time');
  time.textContent = wallClock();
  const k = document.createElement('span');
  k.className = 'kind';
  k.textContent = kind;
  const m = document.createElement('span');
  m.className = 'msg';
  m.textContent = message;
  li.append(time, k, m);
  logList.insertBefore(li, logList.firstChild);
  while (logList.children.length > LOG_CAP) logList.lastChild.remove();
}
$('btn-log-clear').addEventListener('click', () => { logList.textContent = ''; });

function describeRpcError(err) {
  if (!isObj(err)) return String(err);
  const code = isNum(err.code) ? err.code : null;
  const known = code !== null ? RPC_ERRORS[String(code)] : null;
  const msg = isStr(err.message) ? err.message : '';
  const head = known ? `${known} (${code})` : code !== null ? `error ${code}` : 'error';
  return msg && msg.toLowerCase() !== (known || '').toLowerCase() ? `${head}: ${msg}` : head;
}

// --- JSON-RPC over WebSocket with reconnect --------------------------------------------------

class RpcSocket {
  constructor(url) {
    this.url = url;
    this.ws = null;
    this.nextId = 1;
    this.pending = new Map();   // id -> {resolve, reject, timer, method}
    this.onOpen = () => {};
    this.onClose = () => {};
    this.onNotification = () => {};
    this.retryTimer = null;
  }

  get open() { return this.ws !== null && this.ws.readyState === WebSocket.OPEN; }

  connect() {
    clearTimeout(this.retryTimer);
    let ws;
    try {
      ws = new WebSocket(this.url);
    } catch (err) {
      addLog('client', 'error', `cannot open ${this.url}: ${err && err.message ? err.message : err}`);
      this.scheduleReconnect();
      return;
    }
    this.ws = ws;
    ws.onopen = () => {
      S.attempt = 0;
      this.onOpen();
    };
    ws.onmessage = (ev) => this.handleMessage(ev.data);
    ws.onerror = () => {};  // onclose follows and handles it
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      for (const [, p] of this.pending) {
        clearTimeout(p.timer);
        p.reject({ code: null, message: 'connection closed before the reply' });
      }
      this.pending.clear();
      this.onClose(ev);
      this.scheduleReconnect();
    };
  }

  scheduleReconnect() {
    // Exponential backoff 0.5 s … 10 s with ±20 % jitter, so many pages don't reconnect in step.
    const base = Math.min(10000, 500 * 2 ** Math.min(S.attempt, 5));
    const delay = base * (0.8 + 0.4 * Math.random());
    S.attempt += 1;
    S.reconnectAt = performance.now() + delay;
    this.retryTimer = setTimeout(() => this.connect(), delay);
  }

  /** Forces a reconnect (used when the connection looks dead). */
  drop() { if (this.ws) this.ws.close(); }

  call(method, params = {}, timeoutMs = 10000) {
    return new Promise((resolve, reject) => {
      if (!this.open) {
        reject({ code: null, message: 'not connected to the server' });
        return;
      }
      const id = this.nextId++;
      const timer = setTimeout(() => {
        this.pending.delete(id);
        reject({ code: null, message: `no reply within ${timeoutMs / 1000} s`, timeout: true });
      }, timeoutMs);
      this.pending.set(id, { resolve, reject, timer, method });
      try {
        this.ws.send(JSON.stringify({ jsonrpc: '2.0', id, method, params }));
      } catch (err) {
        clearTimeout(timer);
        this.pending.delete(id);
        reject({ code: null, message: `send failed: ${err && err.message ? err.message : err}` });
      }
    });
  }

  handleMessage(text) {
    S.lastMessageAt = performance.now();
    let msg;
    try {
      msg = JSON.parse(text);
    } catch (_) {
      addLog('client', 'warn', `server sent a frame that is not JSON (${String(text).slice(0, 80)})`);
      return;
    }
    const batch = Array.isArray(msg) ? msg : [msg];
    for (const m of batch) {
      if (!isObj(m)) continue;
      try {
        if ('id' in m && m.id !== null && ('result' in m || 'error' in m)) {
          const p = this.pending.get(m.id);
          if (!p) continue;
          this.pending.delete(m.id);
          clearTimeout(p.timer);
          if ('error' in m) p.reject(isObj(m.error) ? m.error : { code: null, message: String(m.error) });
          else p.resolve(m.result);
        } else if (isStr(m.method)) {
          this.onNotification(m.method, isObj(m.params) ? m.params : {});
        } else if ('error' in m) {
          // An error without a matching id (e.g. a parse error reply with id null).
          const text = describeRpcError(m.error);
          addLog('server', 'error', text);
          toast(`Server error: ${text}`);
        }
      } catch (err) {
        reportBug('message', err);
      }
    }
  }
}

const wsUrl = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`;
const rpc = new RpcSocket(wsUrl);

rpc.onOpen = async () => {
  S.conn = 'connected';
  S.authenticated = false;
  S.authRejected = false;
  S.authUnverified = false;
  addLog('client', 'client', `connected to ${wsUrl}`);
  renderHeader();
  if (S.token) await authenticate();
  try {
    await rpc.call('subscribe', { topics: ['*'], rate_hz: 20 });
  } catch (err) {
    const text = describeRpcError(err);
    addLog('client', 'error', `subscribe failed: ${text}`);
    toast(`Could not subscribe to telemetry: ${text}`);
  }
  refreshStatus();
};

rpc.onClose = (ev) => {
  const wasConnected = S.conn === 'connected';
  S.conn = 'reconnecting';
  S.authenticated = false;
  S.authUnverified = false;
  if (wasConnected) {
    addLog('client', 'warn', `connection lost${ev && ev.code ? ` (close code ${ev.code}${ev.reason ? `: ${ev.reason}` : ''})` : ''}; reconnecting`);
  }
  renderHeader();
};

async function authenticate() {
  try {
    const res = await rpc.call('authenticate', { token: S.token });
    S.authenticated = !isObj(res) || res.authenticated !== false;
    if (isObj(res) && typeof res.controller === 'boolean') S.controller = res.controller;
    if (!S.authenticated) {
      S.authRejected = true;
      toast('The server did not accept the token; commands are disabled.');
    }
    addLog('client', S.authenticated ? 'client' : 'error',
      S.authenticated ? `token accepted${S.controller === false ? ' (another client holds control)' : ''}` : 'token rejected');
  } catch (err) {
    if (isObj(err) && err.code === -32601) {
      // A server without `authenticate`: keep the buttons usable; it will refuse what it must.
      S.authUnverified = true;
      addLog('client', 'warn', 'server has no "authenticate" method; commands are sent unverified');
    } else {
      S.authRejected = isObj(err) && err.code === -32001;
      const text = describeRpcError(err);
      addLog('client', 'error', `authenticate failed: ${text}`);
      toast(`Token not accepted: ${text}`);
    }
  }
  renderHeader();
}

async function refreshStatus() {
  try {
    applyStatus(await rpc.call('status'));
  } catch (err) {
    if (isObj(err) && err.timeout) {
      addLog('client', 'warn', 'server did not answer "status"; reconnecting');
      rpc.drop();
    } else {
      addLog('client', 'warn', `status failed: ${describeRpcError(err)}`);
    }
  }
}

function applyStatus(st) {
  if (!isObj(st)) return;
  if (isStr(st.backend)) S.backend = st.backend;
  if (typeof st.controller === 'boolean' && (S.authenticated || S.authUnverified)) S.controller = st.controller;
  if (isObj(st.operating_state)) applyOperatingState(st.operating_state);
  if (isObj(st.needle) && typeof st.needle.tracked === 'boolean' && S.needleState === null) {
    S.needleState = st.needle.tracked ? 'tracked' : 'lost';
  }
  if (isStr(st.task_state)) setTaskState(st.task_state, isStr(st.phase) ? st.phase : undefined);
  renderHeader();
}

function applyOperatingState(os) {
  if (isStr(os.state)) S.op.state = os.state;
  if (typeof os.is_homed === 'boolean') S.op.is_homed = os.is_homed;
  if (typeof os.is_busy === 'boolean') S.op.is_busy = os.is_busy;
}

// --- notifications ---------------------------------------------------------------------------

const seenUnknown = new Set();
rpc.onNotification = (method, params) => {
  if (method === 'telemetry') {
    S.lastTelemetryAt = performance.now();
    const topic = params.topic;
    const data = isObj(params.data) ? params.data : {};
    const stamp = isNum(params.stamp) ? params.stamp : null;
    const handler = TOPIC_HANDLERS[topic];
    if (handler) {
      try { handler(data, stamp); } catch (err) { reportBug(`telemetry ${topic}`, err); }
    } else if (!seenUnknown.has(`topic:${topic}`)) {
      seenUnknown.add(`topic:${topic}`);
      addLog('client', 'info', `telemetry topic "${topic}" is not shown on this page`);
    }
  } else if (method === 'event') {
    try { handleEvent(params); } catch (err) { reportBug('event', err); }
  } else if (!seenUnknown.has(`method:${method}`)) {
    seenUnknown.add(`method:${method}`);
    addLog('client', 'info', `server notification "${method}" is not shown on this page`);
  }
};

function handleEvent(ev) {
  const type = ev.type;
  if (type === 'task_state') {
    const to = isStr(ev.to) ? ev.to : null;
    const from = isStr(ev.from) ? ev.from : '?';
    const reason = isStr(ev.reason) && ev.reason ? ` — ${ev.reason}` : '';
    addLog('state', 'state', `${from} → ${to ?? '?'}${reason}`);
    if (to) {
      if (isNum(ev.stamp)) S.lastStateEventStamp = ev.stamp;
      setTaskState(to);
    }
  } else if (type === 'task_finished') {
    const outcome = isStr(ev.outcome) ? ev.outcome : 'unknown';
    S.lastOutcome = outcome;
    $('task-state').dataset.outcome = outcome;
    const extras = Object.entries(ev)
      .filter(([k]) => !['type', 'outcome', 'stamp'].includes(k))
      .map(([k, v]) => `${k}=${typeof v === 'object' ? JSON.stringify(v) : v}`)
      .join(', ');
    const level = outcome === 'grasped' ? 'good' : outcome === 'aborted' ? 'warn' : 'error';
    addLog('task', level, `task finished: ${outcome}${extras ? ` (${extras})` : ''}`);
    if (outcome !== 'grasped') toast(`Task finished: ${outcome}`, outcome === 'aborted' ? 'info' : 'error');
    renderHint();
  } else if (type === 'log') {
    const level = ['info', 'warn', 'error'].includes(ev.level) ? ev.level : 'info';
    addLog('log', level, isStr(ev.message) ? ev.message : JSON.stringify(ev));
    if (level === 'error') toast(isStr(ev.message) ? ev.message : 'server reported an error');
  } else {
    addLog(isStr(type) ? type.slice(0, 8) : 'event', 'info', JSON.stringify(ev).slice(0, 300));
  }
}

// --- header, task bar, buttons ---------------------------------------------------------------

function setPill(el, text, kind) {
  el.textContent = text;
  el.className = `pill pill-${kind}`;
}

function renderHeader() {
  const conn = $('conn-state');
  conn.dataset.state = S.conn;
  if (S.conn === 'connected') setPill(conn, 'connected', 'good');
  else if (S.conn === 'connecting') setPill(conn, 'connecting…', 'warn');
  else {
    const secs = Math.max(0, (S.reconnectAt - performance.now()) / 1000);
    setPill(conn, `reconnecting${rpc.ws ? '…' : ` in ${secs.toFixed(0)} s`} (attempt ${S.attempt})`, 'bad');
  }

  const auth = $('auth-state');
  if (!S.token) setPill(auth, 'no token: read-only', 'muted');
  else if (S.authRejected) setPill(auth, 'token rejected', 'bad');
  else if (S.authenticated || S.authUnverified) {
    if (S.controller === false) setPill(auth, 'token ok, not controller', 'warn');
    else setPill(auth, S.authUnverified ? 'token (unverified)' : S.controller ? 'token ok, controller' : 'token ok', 'good');
  } else setPill(auth, 'token (not yet verified)', 'muted');
  auth.title = S.controller === false ? 'Another client holds control of the robot.' : '';
  $('btn-token').hidden = Boolean(S.token) && !S.authRejected;

  setPill($('backend'), S.backend ?? '—', S.backend ? 'info' : 'muted');

  const op = $('op-state');
  op.dataset.state = S.op.state ?? '';
  op.dataset.homed = S.op.is_homed === null ? '' : String(S.op.is_homed);
  op.dataset.busy = S.op.is_busy === null ? '' : String(S.op.is_busy);
  if (!S.op.state) setPill(op, '—', 'muted');
  else {
    const parts = [S.op.state];
    if (S.op.is_homed !== null) parts.push(S.op.is_homed ? 'homed' : 'not homed');
    if (S.op.is_busy) parts.push('busy');
    const kind = S.op.state === 'ENABLED' ? (S.op.is_homed === false ? 'warn' : 'good') : S.op.state === 'FAULT' ? 'bad' : 'warn';
    setPill(op, parts.join(' · '), kind);
  }
  $('robot-stale').hidden = !S.robotStale;

  const ns = $('needle-state');
  ns.dataset.state = S.needleState ?? '';
  setPill(ns, S.needleState ?? '—', S.needleState === 'tracked' ? 'good' : S.needleState === 'partial' ? 'warn' : S.needleState === 'lost' ? 'bad' : 'muted');

  renderButtons();
  renderHint();
}

function setTaskState(state, phase) {
  if (!isStr(state)) return;
  if (phase !== undefined) S.phase = phase;
  else if (state !== S.taskState) S.phase = null;  // the old phase belonged to the old state
  if (state === S.taskState) {
    $('task-phase').textContent = S.phase || '—';
    return;
  }
  if (state === 'IDLE') { S.visited.clear(); S.lastOutcome = null; delete $('task-state').dataset.outcome; }
  S.taskState = state;
  S.visited.add(state);
  const el = $('task-state');
  el.textContent = state;
  el.dataset.state = state;
  $('task-phase').textContent = S.phase || '—';
  for (const li of $('state-diagram').children) {
    const s = li.dataset.state;
    li.classList.toggle('current', s === state);
    li.classList.toggle('visited', S.visited.has(s) && s !== state);
    if (s === state) li.setAttribute('aria-current', 'step'); else li.removeAttribute('aria-current');
  }
  if (!TASK_STATES.includes(state)) addLog('client', 'warn', `unknown task state "${state}"`);
  renderButtons();
  renderHint();
}

const buttons = [...document.querySelectorAll('.controls button[data-method]')];
const inFlight = new Set();

function renderButtons() {
  const connected = S.conn === 'connected';
  const mayCommand = S.authenticated || S.authUnverified;
  for (const b of buttons) {
    const needsToken = b.hasAttribute('data-needs-token');
    let why = '';
    if (!connected) why = 'Not connected to the server.';
    else if (needsToken && !S.token) why = 'Needs the token: open the URL printed by `needlepick run` (it ends in #token=…) or use "enter token".';
    else if (needsToken && S.authRejected) why = 'The server rejected the token.';
    else if (needsToken && !mayCommand) why = 'Waiting for the server to accept the token…';
    b.disabled = Boolean(why) || inFlight.has(b.id);
    b.title = why || buttonHelp[b.id] || '';
  }
}

const buttonHelp = {
  'btn-start': 'Track the needle, approach it, grasp it and bring it back (from IDLE, robot enabled and homed).',
  'btn-abort': 'Stop the task now and hold the arm where it is.',
  'btn-home': 'Move the arm to its home position.',
  'btn-enable': 'Power the arm (operating state → ENABLED).',
  'btn-disable': 'Remove power from the arm.',
  'btn-reset': 'Return a finished task (DONE, ABORTED, FAULT) to IDLE.',
};

function renderHint() {
  let hint = '';
  let suggest = null;
  const op = S.op;
  if (S.conn !== 'connected') hint = 'Waiting for the server…';
  else if (ACTIVE_STATES.has(S.taskState)) hint = 'Task running. Abort stops the arm at once.';
  else if (!S.token) hint = 'Read-only: commands need the token from the URL printed by `needlepick run`.';
  else if (op.state === 'FAULT') hint = 'Robot in FAULT: see the events; Disable, then Enable and Home.';
  else if (op.state && op.state !== 'ENABLED') { hint = `Robot ${op.state}: press Enable.`; suggest = 'btn-enable'; }
  else if (op.is_homed === false) { hint = op.is_busy ? 'Homing…' : 'Robot not homed: press Home.'; suggest = op.is_busy ? null : 'btn-home'; }
  else if (FINISHED_STATES.has(S.taskState)) {
    hint = `Task ${S.taskState}${S.lastOutcome ? ` (${S.lastOutcome})` : ''}: press Reset to run again.`;
    suggest = 'btn-reset';
  } else if (S.taskState === 'IDLE') { hint = 'Ready: press Start grasp.'; suggest = 'btn-start'; }
  $('hint').textContent = hint;
  for (const b of buttons) b.classList.toggle('suggested', b.id === suggest);
}

for (const b of buttons) {
  b.addEventListener('click', async () => {
    const method = b.dataset.method;
    const label = METHOD_LABELS[method] || method;
    inFlight.add(b.id);
    b.setAttribute('aria-busy', 'true');
    renderButtons();
    addLog('client', 'client', `${label} requested`);
    try {
      const res = await rpc.call(method, {});
      addLog('client', 'client', `${label} accepted${isObj(res) && Object.keys(res).length ? `: ${JSON.stringify(res).slice(0, 200)}` : ''}`);
      if (isObj(res)) applyStatus(res);
    } catch (err) {
      const text = describeRpcError(err);
      addLog('client', 'error', `${label} refused: ${text}`);
      toast(`${label} refused: ${text}`);
    } finally {
      inFlight.delete(b.id);
      b.removeAttribute('aria-busy');
      renderButtons();
    }
  });
}

$('btn-token').addEventListener('click', async () => {
  const t = window.prompt('Token (the part after #token= in the URL printed by `needlepick run`):', '');
  if (!t || !t.trim()) return;
  S.token = t.trim();
  S.authRejected = false;
  history.replaceState(null, '', `#token=${encodeURIComponent(S.token)}`);
  renderHeader();
  if (rpc.open) await authenticate();
});
window.addEventListener('hashchange', () => {
  const t = tokenFromHash();
  if (t && t !== S.token) {
    S.token = t;
    S.authRejected = false;
    renderHeader();
    if (rpc.open) authenticate();
  }
});

// Telemetry age, reconnect countdown, dead-connection check: four times a second.
setInterval(() => {
  const age = $('telemetry-age');
  if (S.lastTelemetryAt === null) setPill(age, 'none yet', 'bad');
  else {
    const ms = performance.now() - S.lastTelemetryAt;
    const text = ms < 100 ? 'live (<0.1 s)' : `${(ms / 1000).toFixed(1)} s old`;
    setPill(age, text, ms > STALE_AFTER_MS ? 'bad' : 'good');
  }
  if (S.conn === 'reconnecting') renderHeader();
  if (rpc.open && performance.now() - S.lastMessageAt > 5000) {
    S.lastMessageAt = performance.now();  // one probe per 5 s of silence
    refreshStatus();
  }
}, 250);

// --- cameras ---------------------------------------------------------------------------------

class CameraView {
  constructor(canvas, side) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.side = side;
    this.image = null;
    this.decoding = false;
    this.pendingJpeg = null;
    this.markers = null;       // [[x,y]|null ×3] in pixels
    this.markersFromCamera = false;
    this.tool = null;          // [x,y] or null
    this.size = [640, 480];
    this.decodeFailed = false;
    this.drawQueued = false;
    this.draw();
  }

  setSize(w, h) {
    if (!isNum(w) || !isNum(h) || w <= 0 || h <= 0) return;
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
    this.size = [w, h];
  }

  setJpeg(b64) {
    if (!isStr(b64) || b64.length === 0) return;
    this.pendingJpeg = b64;
    if (!this.decoding) this.decodeNext();
  }

  decodeNext() {
    const b64 = this.pendingJpeg;
    this.pendingJpeg = null;
    if (!b64) return;
    this.decoding = true;
    const img = new Image();
    img.src = `data:image/jpeg;base64,${b64}`;
    img.decode().then(() => {
      this.image = img;
      this.queueDraw();
    }, () => {
      if (!this.decodeFailed) addLog('client', 'warn', `${this.side} camera image could not be decoded`);
      this.decodeFailed = true;
    }).finally(() => {
      this.decoding = false;
      if (this.pendingJpeg) this.decodeNext();
    });
  }

  queueDraw() {
    if (this.drawQueued) return;
    this.drawQueued = true;
    requestAnimationFrame(() => { this.drawQueued = false; this.draw(); });
  }

  draw() {
    const { ctx, canvas } = this;
    const w = canvas.width;
    const h = canvas.height;
    const k = w / 640;  // scale strokes and text with the image size
    ctx.fillStyle = '#000';
    ctx.fillRect(0, 0, w, h);
    if (this.image) ctx.drawImage(this.image, 0, 0, w, h);
    else {
      ctx.fillStyle = '#9aa5b4';
      ctx.font = `${16 * k}px system-ui, sans-serif`;
      ctx.textAlign = 'center';
      ctx.fillText('no camera image yet', w / 2, h / 2);
      ctx.textAlign = 'left';
    }

    // Tool band point: a cyan crosshair.
    const tool = vec2(this.tool);
    if (tool) {
      ctx.strokeStyle = '#00e5ff';
      ctx.lineWidth = 2 * k;
      const r = 10 * k;
      ctx.beginPath();
      ctx.moveTo(tool[0] - r, tool[1]); ctx.lineTo(tool[0] + r, tool[1]);
      ctx.moveTo(tool[0], tool[1] - r); ctx.lineTo(tool[0], tool[1] + r);
      ctx.stroke();
      ctx.beginPath(); ctx.arc(tool[0], tool[1], r * 0.6, 0, 2 * Math.PI); ctx.stroke();
      label(ctx, 'tool', tool[0] + r + 3 * k, tool[1] - r, '#00e5ff', k);
    }

    // Needle markers: green when the needle is tracked, amber when only partly seen.
    const state = S.needleState;
    const colour = state === 'tracked' ? '#3fd47a' : state === 'partial' ? '#ffb000' : '#ff5c5c';
    const markers = arr(this.markers);
    const missing = [];
    for (let i = 0; i < 3; i++) {
      const p = vec2(markers[i]);
      if (!p) { missing.push(MARKER_NAMES[i]); continue; }
      ctx.beginPath();
      ctx.arc(p[0], p[1], 7 * k, 0, 2 * Math.PI);
      ctx.lineWidth = 4 * k;
      ctx.strokeStyle = 'rgba(0,0,0,0.8)';
      ctx.stroke();
      ctx.lineWidth = 2.5 * k;
      ctx.strokeStyle = colour;
      ctx.stroke();
      label(ctx, MARKER_NAMES[i], p[0] + 10 * k, p[1] + 4 * k, colour, k);
    }

    // Tracking flag, top left.
    const flag = state ? `needle ${state}` : 'needle: no data';
    badge(ctx, flag, 8 * k, 8 * k, state ? colour : '#9aa5b4', k);
    if (state && missing.length && missing.length < 3) badge(ctx, `not seen: ${missing.join(', ')}`, 8 * k, 36 * k, '#ffb000', k);
    badge(ctx, this.side, w - 8 * k, 8 * k, '#e6e9ee', k, true);
  }
}

function label(ctx, text, x, y, colour, k) {
  ctx.font = `600 ${13 * k}px system-ui, sans-serif`;
  ctx.lineWidth = 3 * k;
  ctx.strokeStyle = 'rgba(0,0,0,0.85)';
  ctx.strokeText(text, x, y);
  ctx.fillStyle = colour;
  ctx.fillText(text, x, y);
}

function badge(ctx, text, x, y, colour, k, alignRight = false) {
  ctx.font = `700 ${13 * k}px system-ui, sans-serif`;
  const tw = ctx.measureText(text).width;
  const pad = 5 * k;
  const bx = alignRight ? x - tw - 2 * pad : x;
  ctx.fillStyle = 'rgba(0,0,0,0.7)';
  ctx.fillRect(bx, y, tw + 2 * pad, 22 * k);
  ctx.fillStyle = colour;
  ctx.fillText(text, bx + pad, y + 16 * k);
}

const cams = { left: new CameraView($('cam-left'), 'left'), right: new CameraView($('cam-right'), 'right') };

// --- 3D view ---------------------------------------------------------------------------------

const view3d = {
  ready: false,
  pending: {},   // latest data per kind, kept until three.js has loaded
  fitted: false,
};

async function init3d() {
  const host = $('view3d');
  const msg = $('view3d-msg');
  let THREE;
  let OrbitControls;
  try {
    THREE = await import('three');
    ({ OrbitControls } = await import('three/addons/controls/OrbitControls.js'));
  } catch (err) {
    msg.hidden = false;
    msg.textContent = '3D view unavailable: three.js could not be loaded from /vendor/three (run npm install in web/).';
    addLog('client', 'warn', '3D view: three.js not available');
    return;
  }
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true });
  } catch (err) {
    msg.hidden = false;
    msg.textContent = '3D view unavailable: this browser could not start WebGL.';
    addLog('client', 'warn', '3D view: WebGL not available in this browser');
    return;
  }
  renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
  renderer.setClearColor(0x0c1016);
  host.appendChild(renderer.domElement);

  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(45, 1, 0.001, 10);
  camera.up.set(0, 0, 1);  // frame R is z-up
  camera.position.set(0.25, -0.25, 0.15);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(0, 0, -0.08);
  controls.enableDamping = false;

  scene.add(new THREE.AxesHelper(0.02));  // R at the RCM: x red, y green, z blue

  const mat = (color, opts = {}) => new THREE.MeshBasicMaterial({ color, ...opts });
  const sphere = (r, color, opts) => new THREE.Mesh(new THREE.SphereGeometry(r, 16, 12), mat(color, opts));
  const line = (color) => new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color }));

  const armLine = line(0xd7dde6);
  const armJoints = [];
  for (let i = 0; i < 8; i++) { const s = sphere(0.0018, 0xd7dde6); s.visible = false; armJoints.push(s); scene.add(s); }
  const rcm = sphere(0.004, 0x9aa5b4, { wireframe: true });
  rcm.visible = false;
  const jawTip = sphere(0.0028, 0x00e5ff);
  jawTip.visible = false;
  const needleArc = line(0xffb000);
  const needleMarkers = [0, 1, 2].map(() => { const s = sphere(0.0016, 0xffb000); s.visible = false; scene.add(s); return s; });
  const grasp = sphere(0.0025, 0x3fd47a);
  grasp.visible = false;
  const target = new THREE.Mesh(new THREE.OctahedronGeometry(0.003), mat(0xff5fd2, { wireframe: true }));
  target.visible = false;
  const cameraMark = new THREE.Mesh(new THREE.ConeGeometry(0.006, 0.012, 4, 1, true), mat(0x5ab4ff, { wireframe: true }));
  cameraMark.visible = false;
  const planes = new THREE.Group();
  scene.add(armLine, rcm, jawTip, needleArc, grasp, target, cameraMark, planes);

  let lastNeedle = null;
  let dirty = true;
  const requestRender = () => {
    if (dirty) return;
    dirty = true;
    requestAnimationFrame(renderNow);
  };
  function renderNow() {
    dirty = false;
    renderer.render(scene, camera);
  }
  controls.addEventListener('change', requestRender);
  let userMoved = false;  // once the user orbits, the view stays where they put it
  controls.addEventListener('start', () => { userMoved = true; });

  const setLine = (obj, pts) => {
    const v = pts.map((p) => new THREE.Vector3(p[0], p[1], p[2]));
    obj.geometry.dispose();
    obj.geometry = new THREE.BufferGeometry().setFromPoints(v);
    obj.visible = v.length >= 2;
  };
  const place = (obj, p) => {
    const q = vec3m(p);
    obj.visible = Boolean(q);
    if (q) obj.position.set(q[0], q[1], q[2]);
  };

  function pointCamera() {
    // Cone apex points from the camera toward the needle (or the RCM when there is none).
    if (!cameraMark.visible) return;
    const to = lastNeedle ? new THREE.Vector3(...lastNeedle) : new THREE.Vector3(0, 0, -0.1);
    const dir = to.sub(cameraMark.position).normalize();
    cameraMark.quaternion.setFromUnitVectors(new THREE.Vector3(0, -1, 0), dir);
  }

  const apply = {
    robot(d) {
      const frames = arr(d.frames_R_m).map(vec3m).filter(Boolean);
      setLine(armLine, frames);
      armJoints.forEach((s, i) => place(s, frames[i] || null));
      place(rcm, frames[0] || null);
      place(jawTip, vec3m(d.tool_tip_R_m) || frames[frames.length - 1] || null);
    },
    needle(d) {
      setLine(needleArc, arr(d.arc_R_m).map(vec3m).filter(Boolean));
      const m = arr(d.markers_R_m);
      needleMarkers.forEach((s, i) => place(s, m[i] || null));
      lastNeedle = vec3m(d.position_m) || lastNeedle;
      pointCamera();
    },
    task(d) {
      place(grasp, d.grasp_point_R_m);
      place(target, d.target_R_m);
    },
    scene(d) {
      for (const c of [...planes.children]) { c.geometry.dispose(); planes.remove(c); }
      for (const p of arr(d.planes_R)) {
        const corners = arr(isObj(p) ? p.corners_m : null).map(vec3m).filter(Boolean);
        if (corners.length < 3) continue;
        const v = corners.map((c) => new THREE.Vector3(...c));
        const fill = new THREE.BufferGeometry().setFromPoints(v);
        fill.setIndex(v.length >= 4 ? [0, 1, 2, 0, 2, 3] : [0, 1, 2]);
        planes.add(new THREE.Mesh(fill, mat(0x8899aa, { transparent: true, opacity: 0.16, side: THREE.DoubleSide, depthWrite: false })));
        planes.add(new THREE.LineLoop(new THREE.BufferGeometry().setFromPoints(v), new THREE.LineBasicMaterial({ color: 0x8899aa })));
      }
      place(cameraMark, d.camera_R_m);
      pointCamera();
    },
  };

  function fit() {
    const box = new THREE.Box3();
    for (const o of [armLine, needleArc, planes, jawTip, cameraMark]) if (o.visible) box.expandByObject(o);
    if (box.isEmpty()) return false;
    const center = box.getCenter(new THREE.Vector3());
    const radius = Math.max(0.03, box.getSize(new THREE.Vector3()).length() / 2);
    const dir = camera.position.clone().sub(controls.target);
    if (dir.lengthSq() < 1e-12) dir.set(1, -1, 0.6);
    dir.normalize();
    controls.target.copy(center);
    camera.position.copy(center).addScaledVector(dir, radius / Math.tan((camera.fov * Math.PI) / 360) * 1.1);
    controls.update();
    requestRender();
    return true;
  }
  $('btn-view-reset').addEventListener('click', () => { userMoved = false; fit(); });

  const resize = () => {
    const w = Math.max(1, host.clientWidth);
    const h = Math.max(1, host.clientHeight);
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    requestRender();
  };
  new ResizeObserver(resize).observe(host);
  resize();

  view3d.update = (kind, data) => {
    try {
      apply[kind](data);
    } catch (err) {
      reportBug(`3D ${kind}`, err);
    }
    // Fit to what is known when the arm first shows up and whenever the workspace changes.
    if (!userMoved && (kind === 'scene' || (kind === 'robot' && !view3d.fitted))) view3d.fitted = fit() || view3d.fitted;
    requestRender();
  };
  view3d.ready = true;
  for (const [kind, data] of Object.entries(view3d.pending)) view3d.update(kind, data);
  view3d.pending = {};
  renderNow();
}

function update3d(kind, data) {
  if (view3d.ready) view3d.update(kind, data);
  else view3d.pending[kind] = data;
}

// --- plots -----------------------------------------------------------------------------------

/** A rolling window of samples: times plus one array per series. */
class Window {
  constructor(nSeries) { this.t = []; this.ys = Array.from({ length: nSeries }, () => []); this.dirty = false; }
  push(t, values) {
    const last = this.t.length ? this.t[this.t.length - 1] : null;
    if (last !== null && t < last - 1) { this.t.length = 0; this.ys.forEach((y) => { y.length = 0; }); }  // clock restarted
    if (last !== null && t <= last) return;
    this.t.push(t);
    values.forEach((v, i) => this.ys[i].push(isNum(v) ? v : null));
    let drop = 0;
    while (drop < this.t.length && this.t[drop] < t - PLOT_WINDOW_S - 1) drop++;
    if (drop > 0) { this.t.splice(0, drop); this.ys.forEach((y) => y.splice(0, drop)); }
    this.dirty = true;
  }
  relative() {
    const last = this.t.length ? this.t[this.t.length - 1] : 0;
    return [this.t.map((x) => x - last), ...this.ys];
  }
}

const pbvsWin = new Window(1);
const jointWin = new Window(6);
const clientSeconds = () => performance.now() / 1000;
const JOINT_COLOURS = ['#e69f00', '#56b4e9', '#f0e442', '#009e73', '#cc79a7', '#ff7f50'];
const JOINT_NAMES = ['q1 yaw', 'q2 pitch', 'q3 insertion', 'q4 roll', 'q5 wrist pitch', 'q6 wrist yaw'];
const plots = {};

function axis(extra = {}) {
  return {
    stroke: '#9aa5b4', font: '11px system-ui, sans-serif',
    grid: { stroke: '#2b3340', width: 1 }, ticks: { stroke: '#2b3340', width: 1 }, size: 40, ...extra,
  };
}

function initPlots() {
  if (typeof window.uPlot !== 'function') {
    for (const id of ['plot-pbvs', 'plot-joints']) $(id).textContent = 'Plots unavailable: uPlot could not be loaded from /vendor/uplot.';
    addLog('client', 'warn', 'plots: uPlot not available');
    return;
  }
  const xScale = { time: false, range: [-PLOT_WINDOW_S, 0] };
  const xAxis = axis({ values: (u, ticks) => ticks.map((t) => `${t.toFixed(0)} s`) });
  const mk = (host, opts, n) => {
    const el = $(host);
    const legendH = opts.legend && opts.legend.show ? 22 : 0;
    const size = () => ({ width: Math.max(100, el.clientWidth), height: Math.max(60, el.clientHeight - legendH) });
    const data = [[], ...Array.from({ length: n }, () => [])];
    const u = new window.uPlot({ ...size(), ...opts }, data, el);
    new ResizeObserver(() => u.setSize(size())).observe(el);
    return u;
  };
  plots.pbvs = mk('plot-pbvs', {
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    scales: { x: xScale, y: { range: (u, min, max) => [0, Math.max(1, isNum(max) ? max * 1.15 : 1)] } },
    axes: [xAxis, axis({ values: (u, ticks) => ticks.map((t) => `${t}`) })],
    series: [{ label: 't' }, { label: '‖e‖ [mm]', stroke: '#ff5fd2', width: 1.5, fill: 'rgba(255,95,210,0.08)' }],
  }, 1);
  $('joint-legend').replaceChildren(...JOINT_NAMES.map((name, i) => {
    const span = document.createElement('span');
    const sw = document.createElement('i');
    sw.style.setProperty('--c', JOINT_COLOURS[i]);
    span.append(sw, name);
    return span;
  }));
  plots.joints = mk('plot-joints', {
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    scales: { x: xScale, rad: { auto: true }, mm: { auto: true } },
    axes: [xAxis, axis({ scale: 'rad', label: 'rad', labelSize: 14 }), axis({ scale: 'mm', side: 1, grid: { show: false }, label: 'mm', labelSize: 14 })],
    series: [{ label: 't' }, ...JOINT_NAMES.map((name, i) => ({
      label: name, stroke: JOINT_COLOURS[i], width: 1.4, scale: i === 2 ? 'mm' : 'rad',
      value: (u, v) => (isNum(v) ? v.toFixed(i === 2 ? 1 : 3) : '—'),
    }))],
  }, 6);
  setInterval(() => {
    try {
      if (pbvsWin.dirty && plots.pbvs) { plots.pbvs.setData(pbvsWin.relative()); pbvsWin.dirty = false; }
      if (jointWin.dirty && plots.joints) { plots.joints.setData(jointWin.relative()); jointWin.dirty = false; }
    } catch (err) {
      reportBug('plots', err);
    }
  }, 100);
}

// --- timing table ----------------------------------------------------------------------------

const THREAD_ORDER = ['capture', 'tracking', 'estimation', 'task', 'control'];

function renderTiming(d) {
  const threads = isObj(d.threads) ? d.threads : null;
  if (threads) {
    const names = [...THREAD_ORDER.filter((n) => n in threads), ...Object.keys(threads).filter((n) => !THREAD_ORDER.includes(n))];
    const tbody = $('timing-table').tBodies[0];
    tbody.textContent = '';
    for (const name of names) {
      const t = isObj(threads[name]) ? threads[name] : {};
      const period = isObj(t.period_ms) ? t.period_ms : {};
      const compute = isObj(t.compute_ms) ? t.compute_ms : {};
      const tr = tbody.insertRow();
      const cell = (text, cls) => { const c = tr.insertCell(); c.textContent = text; if (cls) c.className = cls; return c; };
      const th = document.createElement('th');
      th.scope = 'row';
      th.textContent = name;
      th.style.textAlign = 'left';
      th.style.color = 'var(--text)';
      tr.appendChild(th);
      cell(fmt(t.rate_hz, 1));
      cell(`${fmt(period.mean, 2)}±${fmt(period.std, 2)}`);
      cell(fmt(period.max, 2), isNum(period.max) && isNum(period.mean) && period.max > 3 * period.mean ? 'warn' : '');
      cell(`${fmt(compute.mean, 2)}/${fmt(compute.max, 2)}`);
      cell(isNum(t.overruns) ? String(t.overruns) : '—', isNum(t.overruns) && t.overruns > 0 ? 'warn' : '');
      tr.title = isNum(t.iterations) ? `${name}: ${t.iterations} iterations` : '';
    }
  }
  const queues = isObj(d.queues) ? d.queues : null;
  if (queues) {
    const tbody = $('queue-table').tBodies[0];
    tbody.textContent = '';
    for (const [name, q0] of Object.entries(queues)) {
      const q = isObj(q0) ? q0 : {};
      const tr = tbody.insertRow();
      tr.insertCell().textContent = name;
      tr.insertCell().textContent = isNum(q.depth) ? String(q.depth) : '—';
      const drops = tr.insertCell();
      drops.textContent = isNum(q.drops) ? String(q.drops) : '—';
      if (isNum(q.drops) && q.drops > 0) drops.className = 'warn';
    }
  }
  const g = isObj(d.glass_to_servo_ms) ? d.glass_to_servo_ms : null;
  if (g) {
    $('g2s-median').textContent = isNum(g.median) ? `${g.median.toFixed(1)} ms` : '—';
    $('g2s-p99').textContent = isNum(g.p99) ? `${g.p99.toFixed(1)} ms` : '—';
    $('g2s-count').textContent = isNum(g.count) ? String(g.count) : '—';
  }
}

// --- topic handlers --------------------------------------------------------------------------

const TOPIC_HANDLERS = {
  robot(d, stamp) {
    if (isObj(d.operating_state)) applyOperatingState(d.operating_state);
    S.robotStale = d.stale === true;
    const q = isObj(d.measured_js) ? arr(d.measured_js.position) : [];
    if (q.length) {
      jointWin.push(stamp ?? clientSeconds(), [0, 1, 2, 3, 4, 5].map((i) => (i === 2 && isNum(q[2]) ? q[2] * 1000 : q[i])));
    }
    update3d('robot', d);
    renderHeader();
  },
  needle(d) {
    if (isStr(d.state)) S.needleState = d.state;
    for (const side of ['left', 'right']) {
      const cam = cams[side];
      if (isObj(d.markers_px) && !cam.markersFromCamera) cam.markers = d.markers_px[side];
      cam.queueDraw();  // the tracking flag follows the needle state
    }
    const ns = $('needle-state');
    ns.title = isNum(d.latency_ms) ? `tracking latency ${d.latency_ms.toFixed(1)} ms` : '';
    update3d('needle', d);
    renderHeader();
  },
  task(d, stamp) {
    // Telemetry sampled before the latest state event must not roll the state back.
    // (Clocks that differ by more than 5 s are taken as different clocks and not compared.)
    const lag = stamp === null ? 0 : S.lastStateEventStamp - stamp;
    const fresh = !(lag > 0 && lag < 5);
    if (isStr(d.state) && fresh) setTaskState(d.state, isStr(d.phase) ? d.phase : undefined);
    else if (isStr(d.phase) && fresh) setTaskState(S.taskState, d.phase);
    let e = isNum(d.pbvs_error_norm_m) ? d.pbvs_error_norm_m : null;
    const ev = vec3(d.pbvs_error_m);
    if (e === null && ev) e = Math.hypot(...ev);
    if (e !== null) {
      pbvsWin.push(stamp ?? clientSeconds(), [e * 1000]);
      $('pbvs-now').textContent = `${(e * 1000).toFixed(2)} mm`;
    }
    const still = d.needle_still;
    const corr = vec3(d.tool_correction_m);
    $('pbvs-now').title = [
      typeof still === 'boolean' ? `needle ${still ? 'still' : 'moving'}` : '',
      corr ? `tool correction [mm] ${corr.map((c) => (c * 1000).toFixed(1)).join(', ')}` : '',
    ].filter(Boolean).join('; ');
    update3d('task', d);
  },
  timing(d) { renderTiming(d); },
  camera(d) {
    for (const side of ['left', 'right']) {
      const cam = cams[side];
      cam.setSize(d.width, d.height);
      cam.setJpeg(d[`${side}_jpeg`]);
      if (isObj(d.markers_px) && Array.isArray(d.markers_px[side])) {
        cam.markers = d.markers_px[side];
        cam.markersFromCamera = true;  // synchronised with the image: prefer these
      }
      if (isObj(d.tool_px)) cam.tool = d.tool_px[side];
      cam.queueDraw();
    }
  },
  scene(d) { update3d('scene', d); },
};

// --- start -----------------------------------------------------------------------------------

async function initialHttpStatus() {
  // Fills the header before the WebSocket is up; the WebSocket status replaces it.
  try {
    const res = await fetch('/api/status', { cache: 'no-store' });
    if (res.ok) applyStatus(await res.json());
  } catch (_) { /* the WebSocket path reports connection problems */ }
}

renderHeader();
initPlots();
init3d().catch((err) => reportBug('3D init', err));
initialHttpStatus();
rpc.connect();
