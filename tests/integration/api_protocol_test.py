#!/usr/bin/python3
"""Integration test of needlepick's network API against a real `needlepick run`.

    tests/integration/api_protocol_test.py --binary build/bin/needlepick

Starts the server on 127.0.0.1 with an ephemeral port and a random token, then runs named checks:
HTTP endpoints, JSON-RPC error codes over HTTP and WebSocket, Host/Origin checks, authentication
and the single controlling session, hostile input (oversize frames, deep nesting, request floods,
binary garbage), telemetry subscriptions, a stalled client, a full grasp with 40 subscribed
clients plus a stalled one, and the Foxglove WebSocket protocol.

Timing is never asserted (the machine is small and shared): round trips, rates and memory are
printed as figures, and the last stdout line is one JSON object with them. Exit 0 when every
check passed, 1 when one failed, 2 when the server could not be started or the overall time
limit was hit. The server is always stopped at the end (SIGTERM, then SIGKILL), and it is started
with PR_SET_PDEATHSIG so it dies with this script even if the script is killed.

Needs only the standard library and Debian's python3-websockets (10.x).
The helpers (ServerProcess, RpcClient, StalledClient, ...) are reused by
tests/perf/pipeline_bench.py.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import collections
import ctypes
import hashlib
import http.client
import json
import os
import pathlib
import secrets
import select
import shutil
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from typing import Any, Callable, Optional

try:
    import websockets
    import websockets.exceptions
except ImportError:  # pragma: no cover - environment problem, reported clearly
    sys.stderr.write("api_protocol_test: needs python3-websockets (apt-get install python3-websockets)\n")
    sys.exit(2)

# Contract values (src/server/server.h).
PARSE_ERROR = -32700
INVALID_REQUEST = -32600
METHOD_NOT_FOUND = -32601
INVALID_PARAMS = -32602
UNAUTHORIZED = -32001
NOT_ALLOWED = -32002
REFUSED_FOR_SAFETY = -32003
RATE_LIMITED = -32004

TELEMETRY_TOPICS = ["robot", "needle", "task", "timing", "camera"]  # streamed
ALL_TOPICS = TELEMETRY_TOPICS + ["scene"]  # scene is sent once
MOTION_METHODS = ["start_grasp", "home", "enable", "disable", "reset"]
MOVING_STATES = {"FOLLOWING", "APPROACHING", "GRASPING", "RETURNING"}
MAX_MESSAGE_BYTES = 64 * 1024
STALLED_DISCONNECT_LIMIT_S = 15.0  # queue full for 5 s, plus the kernel buffers filling first
MEMORY_LIMIT_BYTES = 2 * 1024**3

GIB = 1024.0**3
MIB = 1024.0**2


class CheckFailed(AssertionError):
    """A check's expectation did not hold; the message says what and what was seen."""


def expect(condition: bool, message: str) -> None:
    if not condition:
        raise CheckFailed(message)


def note(message: str) -> None:
    print(f"         {message}", flush=True)


def log(message: str) -> None:
    sys.stderr.write(message + "\n")
    sys.stderr.flush()


def percentile(values: list[float], q: float) -> Optional[float]:
    if not values:
        return None
    s = sorted(values)
    k = min(len(s) - 1, max(0, int(round(q / 100.0 * (len(s) - 1)))))
    return s[k]


def summary_ms(values_s: list[float]) -> dict:
    """median/p99/max/mean in milliseconds of a list of durations in seconds."""
    if not values_s:
        return {"count": 0}
    ms = [v * 1e3 for v in values_s]
    return {
        "count": len(ms),
        "median_ms": round(statistics.median(ms), 3),
        "mean_ms": round(statistics.fmean(ms), 3),
        "p99_ms": round(percentile(ms, 99), 3),
        "max_ms": round(max(ms), 3),
    }


# ---------------------------------------------------------------------------------------------
# The server process.


def _die_with_parent() -> None:
    """preexec_fn: the server gets SIGTERM when this script dies (PR_SET_PDEATHSIG)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    except OSError:
        pass


class ServerError(RuntimeError):
    pass


class ServerProcess:
    """`needlepick run --listen 127.0.0.1:0 --token TOKEN`, its first stdout line parsed."""

    def __init__(self, binary: str, token: Optional[str] = None, extra_args: tuple = ()):
        self.binary = binary
        self.token = token or "np-test-" + secrets.token_hex(12)
        self.extra_args = list(extra_args)
        self.proc: Optional[subprocess.Popen] = None
        self.info: dict = {}
        self.host = "127.0.0.1"
        self.port = 0
        self.returncode: Optional[int] = None
        self._stderr = tempfile.TemporaryFile(mode="w+b")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    @property
    def http_base(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://{self.host}:{self.port}/ws"

    @property
    def root_ws_url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

    def start(self, timeout_s: float = 60.0) -> None:
        if not os.access(self.binary, os.X_OK):
            raise ServerError(f"not an executable: {self.binary}")
        cmd = [self.binary, "run", "--listen", "127.0.0.1:0", "--token", self.token] + self.extra_args
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr,
            preexec_fn=_die_with_parent)
        line = self._read_first_line(timeout_s)
        try:
            self.info = json.loads(line)
        except json.JSONDecodeError as e:
            raise ServerError(f"first stdout line is not JSON ({e}): {line!r}") from None
        if "error" in self.info:
            raise ServerError(f"server refused to start: {self.info['error']}")
        listen = self.info.get("listen", "")
        host, _, port = listen.rpartition(":")
        if host != "127.0.0.1" or not port.isdigit():
            raise ServerError(f"unexpected \"listen\" in the start-up line: {self.info}")
        self.port = int(port)
        # Nothing else should come on stdout, but never let a full pipe block the server.
        threading.Thread(target=self._drain_stdout, daemon=True).start()

    def _read_first_line(self, timeout_s: float) -> str:
        assert self.proc is not None and self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        data = b""
        deadline = time.monotonic() + timeout_s
        while b"\n" not in data:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ServerError(f"no start-up line on stdout within {timeout_s:.0f} s"
                                  f"\n--- server stderr ---\n{self.stderr_tail()}")
            ready, _, _ = select.select([fd], [], [], min(left, 0.5))
            if ready:
                chunk = os.read(fd, 65536)
                if not chunk:
                    rc = self.proc.wait(5)
                    raise ServerError(f"server exited (code {rc}) before its start-up line; "
                                      f"stdout: {data!r}\n--- server stderr ---\n{self.stderr_tail()}")
                data += chunk
        return data.split(b"\n", 1)[0].decode("utf-8", "replace")

    def _drain_stdout(self) -> None:
        try:
            while self.proc and self.proc.stdout and self.proc.stdout.read(65536):
                pass
        except (OSError, ValueError):
            pass

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def rss_bytes(self) -> Optional[int]:
        try:
            with open(f"/proc/{self.pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1]) * 1024
        except OSError:
            return None
        return None

    def cpu_seconds(self) -> Optional[float]:
        try:
            with open(f"/proc/{self.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            return None

    def stderr_tail(self, lines: int = 40) -> str:
        try:
            self._stderr.flush()
            self._stderr.seek(0)
            text = self._stderr.read().decode("utf-8", "replace")
            return "\n".join(text.splitlines()[-lines:])
        except (OSError, ValueError):
            return "(stderr unavailable)"

    def stop(self, timeout_s: float = 15.0) -> Optional[int]:
        """SIGTERM, wait, SIGKILL if needed. Returns the exit code (negative: killed by a signal)."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGTERM)
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                log(f"server pid {self.proc.pid} ignored SIGTERM for {timeout_s:.0f} s: SIGKILL")
                self.proc.kill()
                self.proc.wait(10)
        self.returncode = self.proc.returncode
        return self.returncode

    def kill_now(self) -> None:
        """For the hard timeout: no waiting."""
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.proc.kill()
            except OSError:
                pass


# ---------------------------------------------------------------------------------------------
# HTTP.


def http_request(port: int, method: str, path: str, body: Optional[str | bytes] = None,
                 headers: Optional[dict] = None, timeout_s: float = 10.0) -> tuple[int, bytes]:
    """One request on a fresh connection; http.client adds Host unless `headers` has one."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout_s)
    try:
        h = {"Content-Type": "application/json"} if body is not None else {}
        h.update(headers or {})
        conn.request(method, path, body=body, headers=h)
        res = conn.getresponse()
        return res.status, res.read()
    finally:
        conn.close()


def http_rpc(port: int, method: str, params: Any = None, token: Optional[str] = None,
             rpc_id: Any = 1, headers: Optional[dict] = None) -> tuple[int, dict]:
    req: dict = {"jsonrpc": "2.0", "id": rpc_id, "method": method}
    if params is not None:
        req["params"] = params
    h = dict(headers or {})
    if token is not None:
        h["Authorization"] = f"Bearer {token}"
    status, body = http_request(port, "POST", "/api/rpc", json.dumps(req), h)
    return status, (json.loads(body) if status == 200 else {"http_body": body.decode("utf-8", "replace")})


def http_rpc_raw(port: int, body: str | bytes, token: Optional[str] = None) -> tuple[int, dict]:
    h = {"Authorization": f"Bearer {token}"} if token else {}
    status, data = http_request(port, "POST", "/api/rpc", body, h)
    return status, (json.loads(data) if status == 200 else {"http_body": data.decode("utf-8", "replace")})


def http_status(port: int) -> dict:
    status, body = http_request(port, "GET", "/api/status")
    if status != 200:
        raise CheckFailed(f"GET /api/status gave HTTP {status}: {body[:200]!r}")
    return json.loads(body)


def error_code(response: dict) -> Optional[int]:
    err = response.get("error")
    return err.get("code") if isinstance(err, dict) else None


def expect_error(response: dict, code: int, what: str) -> None:
    got = error_code(response)
    expect(got == code, f"{what}: expected error {code}, got {json.dumps(response)[:300]}")


def expect_result(response: dict, what: str) -> dict:
    expect("result" in response, f"{what}: expected a result, got {json.dumps(response)[:300]}")
    return response["result"]


# ---------------------------------------------------------------------------------------------
# WebSocket JSON-RPC client.

_TELEMETRY_PREFIX = '{"jsonrpc":"2.0","method":"telemetry"'


class RpcClient:
    """A JSON-RPC WebSocket client whose reader task runs all the time (reads at full rate).

    Telemetry is counted cheaply (topic and stamp are read from the tail of the text: the server
    writes keys sorted, so "stamp" and "topic" come last); the newest raw message per topic is
    kept for parsing on demand. Responses with an id complete `call()`; responses without a
    matching id (parse errors, rate limiting) go to `unmatched`; events are collected in order.
    """

    def __init__(self, ws, name: str, track_age: bool = False):
        self.ws = ws
        self.name = name
        self.track_age = track_age
        self._next_id = 1
        self._pending: dict[Any, asyncio.Future] = {}
        self.unmatched: asyncio.Queue = asyncio.Queue()
        self.telemetry: collections.Counter = collections.Counter()
        self.telemetry_bytes = 0
        self.last_raw: dict[str, str] = {}
        self.robot_age_s: list[float] = []  # receive wall time − server stamp (robot topic)
        self.events: list[tuple[float, dict]] = []
        self.other_notifications = 0
        self.closed = asyncio.Event()
        self.close_code: Optional[int] = None
        self.close_reason = ""
        self.reader_error: Optional[BaseException] = None
        self._task = asyncio.get_running_loop().create_task(self._read())

    @classmethod
    async def connect(cls, url: str, name: str = "client", track_age: bool = False,
                      **kwargs) -> "RpcClient":
        ws = await websockets.connect(url, max_size=None, compression=None, open_timeout=15,
                                      close_timeout=3, max_queue=256, **kwargs)
        return cls(ws, name, track_age)

    # -- reading ---------------------------------------------------------------------------

    async def _read(self) -> None:
        try:
            async for msg in self.ws:
                self._dispatch(msg)
        except websockets.exceptions.ConnectionClosed:
            pass
        except Exception as e:  # a bug in this script: keep it visible
            self.reader_error = e
        finally:
            self.close_code = self.ws.close_code
            self.close_reason = self.ws.close_reason or ""
            self.closed.set()
            for fut in self._pending.values():
                if not fut.done():
                    fut.set_exception(ConnectionError(
                        f"{self.name}: connection closed (code {self.close_code}) before the reply"))
            self._pending.clear()

    def _dispatch(self, msg) -> None:
        if isinstance(msg, bytes):
            self.unmatched.put_nowait({"binary": msg})
            return
        if msg.startswith(_TELEMETRY_PREFIX):
            i = msg.rfind('"topic":"')
            if i >= 0:
                j = msg.find('"', i + 9)
                topic = msg[i + 9:j]
                self.telemetry[topic] += 1
                self.telemetry_bytes += len(msg)
                self.last_raw[topic] = msg
                if self.track_age and topic == "robot":
                    k = msg.rfind('"stamp":', 0, i)
                    if k >= 0:
                        try:
                            stamp = float(msg[k + 8:msg.find(",", k)])
                            self.robot_age_s.append(time.time() - stamp)
                        except ValueError:
                            pass
                return
        j = json.loads(msg)
        if "method" in j and "id" not in j:
            if j["method"] == "event":
                self.events.append((time.monotonic(), j.get("params", {})))
            elif j["method"] == "telemetry":
                topic = j.get("params", {}).get("topic", "?")
                self.telemetry[topic] += 1
                self.telemetry_bytes += len(msg)
                self.last_raw[topic] = msg
            else:
                self.other_notifications += 1
            return
        rid = j.get("id")
        fut = self._pending.pop(rid, None) if rid is not None else None
        if fut is not None and not fut.done():
            fut.set_result(j)
        else:
            self.unmatched.put_nowait(j)

    def last(self, topic: str) -> Optional[dict]:
        raw = self.last_raw.get(topic)
        return json.loads(raw)["params"] if raw else None

    # -- requests --------------------------------------------------------------------------

    def _new_id(self) -> int:
        rid = self._next_id
        self._next_id += 1
        return rid

    async def call(self, method: str, params: Any = None, timeout_s: float = 10.0) -> dict:
        rid = self._new_id()
        req: dict = {"jsonrpc": "2.0", "id": rid, "method": method}
        if params is not None:
            req["params"] = params
        fut = asyncio.get_running_loop().create_future()
        self._pending[rid] = fut
        await self.ws.send(json.dumps(req))
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except asyncio.TimeoutError:
            self._pending.pop(rid, None)
            raise CheckFailed(f"{self.name}: no reply to {method} within {timeout_s:.0f} s") from None

    async def send_raw(self, data: str | bytes) -> None:
        await self.ws.send(data)

    async def next_unmatched(self, timeout_s: float = 5.0) -> dict:
        try:
            return await asyncio.wait_for(self.unmatched.get(), timeout_s)
        except asyncio.TimeoutError:
            raise CheckFailed(f"{self.name}: no reply within {timeout_s:.0f} s") from None

    async def authenticate(self, token: str) -> dict:
        return expect_result(await self.call("authenticate", {"token": token}),
                             f"{self.name}: authenticate")

    async def wait_event(self, pred: Callable[[dict], bool], timeout_s: float,
                         since: int = 0) -> tuple[float, dict]:
        """The first event at index >= since matching pred; (monotonic receive time, params)."""
        deadline = time.monotonic() + timeout_s
        i = since
        while True:
            while i < len(self.events):
                if pred(self.events[i][1]):
                    return self.events[i]
                i += 1
            if self.closed.is_set():
                raise CheckFailed(f"{self.name}: connection closed (code {self.close_code}) "
                                  "while waiting for an event")
            if time.monotonic() > deadline:
                raise CheckFailed(f"{self.name}: no matching event within {timeout_s:.0f} s; events: "
                                  + json.dumps([e for _, e in self.events[since:]])[:600])
            await asyncio.sleep(0.02)

    async def wait_telemetry(self, topics: list[str], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while any(self.telemetry[t] == 0 for t in topics):
            if time.monotonic() > deadline:
                missing = [t for t in topics if self.telemetry[t] == 0]
                raise CheckFailed(f"{self.name}: no telemetry for {missing} within {timeout_s:.0f} s "
                                  f"(got {dict(self.telemetry)})")
            if self.closed.is_set():
                raise CheckFailed(f"{self.name}: closed (code {self.close_code}) waiting for telemetry")
            await asyncio.sleep(0.05)

    async def close(self) -> None:
        try:
            await asyncio.wait_for(self.ws.close(), 5)
        except (asyncio.TimeoutError, OSError, websockets.exceptions.WebSocketException):
            pass
        self._task.cancel()
        try:
            await self._task
        except (asyncio.CancelledError, Exception):
            pass


async def close_all(clients) -> None:
    await asyncio.gather(*(c.close() for c in clients if c is not None), return_exceptions=True)


# ---------------------------------------------------------------------------------------------
# A raw WebSocket client that stops reading (the stalled client).


def ws_frame(payload: bytes, opcode: int = 0x1) -> bytes:
    """One masked client frame."""
    mask = os.urandom(4)
    n = len(payload)
    header = bytes([0x80 | opcode])
    if n < 126:
        header += bytes([0x80 | n])
    elif n < 65536:
        header += bytes([0x80 | 126]) + struct.pack(">H", n)
    else:
        header += bytes([0x80 | 127]) + struct.pack(">Q", n)
    masked = bytes(b ^ mask[i & 3] for i, b in enumerate(payload))
    return header + mask + masked


def tcp_state(local_port: int, remote_port: int) -> Optional[str]:
    """State (hex, '01' established) of the kernel socket local_port→remote_port, None if gone."""
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table) as f:
                next(f)
                for line in f:
                    parts = line.split()
                    if (int(parts[1].rsplit(":", 1)[1], 16) == local_port
                            and int(parts[2].rsplit(":", 1)[1], 16) == remote_port):
                        return parts[3]
        except OSError:
            continue
    return None


class StalledClient:
    """Does the WebSocket handshake by hand, sends requests, and never reads afterwards.

    Whether the server has dropped it is seen from the server's side of the connection in
    /proc/net/tcp (ESTABLISHED or not), so checking never un-stalls the client."""

    def __init__(self, port: int, path: str = "/ws", rcvbuf: int = 4096,
                 headers: Optional[dict] = None):
        self.port = port
        self.path = path
        self.rcvbuf = rcvbuf
        self.headers = headers or {}
        self.sock: Optional[socket.socket] = None
        self.local_port = 0
        self.opened_at = 0.0

    def handshake(self, timeout_s: float = 10.0) -> int:
        """Connects and upgrades; returns the HTTP status of the answer (101 when upgraded)."""
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.rcvbuf)  # before connect: window
        s.settimeout(timeout_s)
        s.connect(("127.0.0.1", self.port))
        self.sock = s
        self.local_port = s.getsockname()[1]
        key = base64.b64encode(os.urandom(16)).decode()
        headers = {"Host": f"127.0.0.1:{self.port}", "Upgrade": "websocket", "Connection": "Upgrade",
                   "Sec-WebSocket-Key": key, "Sec-WebSocket-Version": "13"}
        headers.update(self.headers)
        request = f"GET {self.path} HTTP/1.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        s.sendall((request + "\r\n").encode())
        response = b""
        while b"\r\n\r\n" not in response:
            b = s.recv(1)  # byte by byte: nothing after the headers is consumed
            if not b:
                break
            response += b
        status_line = response.split(b"\r\n", 1)[0].decode("latin-1")
        parts = status_line.split()
        status = int(parts[1]) if len(parts) > 1 and parts[1].isdigit() else 0
        if status == 101:
            accept = base64.b64encode(hashlib.sha1(
                (key + "258EAFA5-E914-47DA-95CA-C5AB0DC85B11").encode()).digest()).decode()
            if f"sec-websocket-accept: {accept}".lower() not in response.decode("latin-1").lower():
                raise CheckFailed(f"bad Sec-WebSocket-Accept in {response!r}")
        self.opened_at = time.monotonic()
        return status

    def send_json(self, obj: dict) -> None:
        assert self.sock is not None
        self.sock.sendall(ws_frame(json.dumps(obj).encode()))

    def subscribe_all(self, rate_hz: float = 50.0) -> None:
        self.send_json({"jsonrpc": "2.0", "id": 1, "method": "subscribe",
                        "params": {"topics": ["*"], "rate_hz": rate_hz}})

    def server_side_state(self) -> Optional[str]:
        return tcp_state(self.port, self.local_port)

    def dropped_by_server(self) -> bool:
        return self.server_side_state() != "01"

    def drain(self, timeout_s: float = 10.0) -> dict:
        """Reads what is buffered; reports bytes, whether EOF came and any close frame's code."""
        assert self.sock is not None
        data = bytearray()
        eof = False
        deadline = time.monotonic() + timeout_s
        self.sock.settimeout(1.0)
        while time.monotonic() < deadline:
            try:
                chunk = self.sock.recv(1 << 20)
            except socket.timeout:
                break
            except OSError:
                eof = True
                break
            if not chunk:
                eof = True
                break
            data += chunk
        return {"bytes": len(data), "eof": eof, "close_code": _find_close_code(bytes(data))}

    def close(self) -> None:
        if self.sock is not None:
            try:
                self.sock.close()
            except OSError:
                pass
            self.sock = None


def _find_close_code(data: bytes) -> Optional[int]:
    """Walks server frames (unmasked) and returns the code of a close frame, if any."""
    i = 0
    while i + 2 <= len(data):
        opcode = data[i] & 0x0F
        n = data[i + 1] & 0x7F
        j = i + 2
        if n == 126:
            if j + 2 > len(data):
                return None
            n = struct.unpack(">H", data[j:j + 2])[0]
            j += 2
        elif n == 127:
            if j + 8 > len(data):
                return None
            n = struct.unpack(">Q", data[j:j + 8])[0]
            j += 8
        if opcode == 0x8:
            return struct.unpack(">H", data[j:j + 2])[0] if n >= 2 and j + 2 <= len(data) else 1005
        i = j + n
    return None


# ---------------------------------------------------------------------------------------------
# Shared steps.


async def wait_task_state(port: int, states: set[str] | str, timeout_s: float) -> dict:
    wanted = {states} if isinstance(states, str) else states
    deadline = time.monotonic() + timeout_s
    while True:
        st = await asyncio.to_thread(http_status, port)
        if st.get("task_state") in wanted:
            return st
        if time.monotonic() > deadline:
            raise CheckFailed(f"task_state {st.get('task_state')} after {timeout_s:.0f} s, "
                              f"expected {sorted(wanted)}")
        await asyncio.sleep(0.1)


async def ensure_idle(server: ServerProcess) -> None:
    """Brings the task to IDLE (abort first when it moves). Uses a fresh authenticated session."""
    st = await asyncio.to_thread(http_status, server.port)
    if st["task_state"] == "IDLE":
        return
    c = await RpcClient.connect(server.ws_url, "ensure-idle")
    try:
        await c.authenticate(server.token)
        if st["task_state"] in MOVING_STATES:
            await c.call("abort")
        r = await c.call("reset")
        if "error" in r:  # someone else controls: the bearer token over HTTP
            await asyncio.to_thread(http_rpc, server.port, "abort", None, server.token)
            await asyncio.to_thread(http_rpc, server.port, "reset", None, server.token)
    finally:
        await c.close()
    await wait_task_state(server.port, "IDLE", 10)


async def ensure_ready(server: ServerProcess, on_recover: Optional[Callable[[str], None]] = None,
                       timeout_s: float = 20.0) -> None:
    """Task IDLE and the arm ENABLED and homed. An arm found in FAULT (e.g. the simulated dVRK's
    30 ms watchdog after the process was descheduled) is re-enabled and homed through the API,
    and `on_recover` is told what was found."""
    await ensure_idle(server)
    st = await asyncio.to_thread(http_status, server.port)
    op = st["operating_state"]
    if op["state"] == "ENABLED" and op["is_homed"] and not st.get("robot_stale"):
        return
    if on_recover:
        on_recover(f"arm found {op['state']} (sub_state {op.get('sub_state')!r}, homed {op['is_homed']}); "
                   "re-enabling and homing it through the API")
    c = await RpcClient.connect(server.ws_url, "ensure-ready")
    try:
        await c.authenticate(server.token)
        deadline = time.monotonic() + timeout_s
        sent_home = False
        while True:
            st = await asyncio.to_thread(http_status, server.port)
            op = st["operating_state"]
            if op["state"] == "ENABLED" and op["is_homed"]:
                return
            if time.monotonic() > deadline:
                raise CheckFailed(f"the arm could not be brought back to ENABLED and homed: {op}")
            if op["state"] != "ENABLED":
                await c.call("enable")
            elif not op["is_homed"] and not op["is_busy"] and not sent_home:
                await c.call("home")
                sent_home = True
            await asyncio.sleep(0.3)
    finally:
        await c.close()


class RttProbe:
    """Times `status` round trips on its own connection, every `period_s`, until stopped.
    Also samples the server's RSS."""

    def __init__(self, client: RpcClient, server: ServerProcess, period_s: float = 0.1):
        self.client = client
        self.server = server
        self.period_s = period_s
        self.rtts_s: list[float] = []
        self.errors = 0
        self.rss_max = 0
        self._stop = asyncio.Event()
        self._task: Optional[asyncio.Task] = None

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                r = await self.client.call("status", timeout_s=10)
                if "result" in r:
                    self.rtts_s.append(time.perf_counter() - t0)
                else:
                    self.errors += 1
            except (CheckFailed, ConnectionError):
                self.errors += 1
            except websockets.exceptions.ConnectionClosed:
                self.errors += 1
                break
            rss = self.server.rss_bytes() or 0
            self.rss_max = max(self.rss_max, rss)
            try:
                await asyncio.wait_for(self._stop.wait(), self.period_s)
            except asyncio.TimeoutError:
                pass

    async def stop(self) -> dict:
        self._stop.set()
        if self._task:
            await self._task
            self._task = None
        out = summary_ms(self.rtts_s)
        out["errors"] = self.errors
        return out


def timing_figures(timing: Optional[dict]) -> Optional[dict]:
    """The pipeline's own figures from a `timing` telemetry message's data."""
    if not timing:
        return None
    data = timing.get("data", timing)
    return {
        "threads": data.get("threads"),
        "glass_to_servo_ms": data.get("glass_to_servo_ms"),
        "queues": data.get("queues"),
    }


# ---------------------------------------------------------------------------------------------
# Checks.


class Context:
    def __init__(self, server: ServerProcess):
        self.server = server
        self.figures: dict = {}
        self.warnings: list[str] = []
        self.arm_recoveries: list[str] = []

    async def ready(self, scenario: str) -> None:
        """Before a scenario that moves the arm: IDLE, ENABLED and homed (recovering a FAULT)."""
        def told(what: str) -> None:
            self.arm_recoveries.append(f"before {scenario}: {what}")
            self.warn(f"before {scenario}: {what}")
        await ensure_ready(self.server, told)

    @property
    def port(self) -> int:
        return self.server.port

    def warn(self, message: str) -> None:
        self.warnings.append(message)
        print(f"  WARN   {message}", flush=True)


async def check_http_basics(ctx: Context) -> None:
    status, body = await asyncio.to_thread(http_request, ctx.port, "GET", "/healthz")
    expect(status == 200, f"GET /healthz: HTTP {status}, expected 200")
    st = await asyncio.to_thread(http_status, ctx.port)
    for key in ("task_state", "operating_state", "needle", "measured_js", "jaw"):
        expect(key in st, f"/api/status lacks \"{key}\": {json.dumps(st)[:300]}")
    expect(st["task_state"] in {"IDLE", "FOLLOWING", "APPROACHING", "GRASPING", "RETURNING", "DONE",
                                "ABORTED", "FAULT"}, f"task_state {st['task_state']!r} not in the contract")
    for key in ("state", "is_homed", "is_busy"):
        expect(key in st["operating_state"], f"operating_state lacks \"{key}\": {st['operating_state']}")
    expect(isinstance(st["needle"].get("tracked"), bool), f"needle.tracked not a bool: {st['needle']}")
    expect("position_m" in st["needle"], f"needle lacks position_m: {st['needle']}")
    if st["needle"]["tracked"]:
        expect(isinstance(st["needle"]["position_m"], list) and len(st["needle"]["position_m"]) == 3,
               f"needle.position_m not [x,y,z]: {st['needle']}")
    q = st["measured_js"].get("position")
    expect(isinstance(q, list) and len(q) == 6, f"measured_js.position is not 6 numbers: {q}")
    expect("position" in st["jaw"], f"jaw lacks position: {st['jaw']}")
    expect(st["operating_state"]["state"] == "ENABLED" and st["operating_state"]["is_homed"],
           f"after start-up the arm should be ENABLED and homed: {st['operating_state']}")
    note(f"task_state={st['task_state']} operating_state={st['operating_state']['state']} "
         f"needle.tracked={st['needle']['tracked']}")


async def check_http_rpc_errors(ctx: Context) -> None:
    port, token = ctx.port, ctx.server.token
    call = lambda *a, **k: asyncio.to_thread(http_rpc, port, *a, **k)  # noqa: E731
    raw = lambda body, tok=None: asyncio.to_thread(http_rpc_raw, port, body, tok)  # noqa: E731

    status, r = await call("start_grasp")
    expect(status == 200, f"POST /api/rpc start_grasp without token: HTTP {status}")
    expect_error(r, UNAUTHORIZED, "start_grasp without Authorization")
    expect(r.get("id") == 1, f"the error should carry the request id 1: {r}")
    _, r = await call("start_grasp", token="wrong-" + token)
    expect_error(r, UNAUTHORIZED, "start_grasp with a wrong bearer token")
    for m in ("home", "enable", "disable", "reset"):
        _, r = await call(m)
        expect_error(r, UNAUTHORIZED, f"{m} without Authorization")
    _, r = await call("status")
    st = expect_result(r, "status without a token")
    expect("task_state" in st, f"status result lacks task_state: {st}")
    _, r = await raw('{"jsonrpc":"2.0","id":1,"method":')
    expect_error(r, PARSE_ERROR, "malformed body")
    # Not UTF-8: the parse error quotes the byte, and its response must still serialise (it
    # used to throw out of the server's io loop).
    _, r = await raw(b'{"jsonrpc":"2.0","id":1,"method":\xff}')
    expect_error(r, PARSE_ERROR, "a body that is not UTF-8")
    _, r = await raw('[{"jsonrpc":"2.0","id":1,"method":"status"}]')
    expect_error(r, INVALID_REQUEST, "a batch")
    _, r = await raw('{"jsonrpc":"1.0","id":1,"method":"status"}')
    expect_error(r, INVALID_REQUEST, "jsonrpc 1.0")
    _, r = await raw('"just a string"')
    expect_error(r, INVALID_REQUEST, "a JSON string as the request")
    _, r = await call("no_such_method")
    expect_error(r, METHOD_NOT_FOUND, "unknown method")
    _, r = await call("status", params=[1, 2])
    expect_error(r, INVALID_PARAMS, "params an array")
    _, r = await call("status", params="x")
    expect_error(r, INVALID_PARAMS, "params a string")
    _, r = await call("start_grasp", params={"unexpected": 1}, token=token)
    expect_error(r, INVALID_PARAMS, "start_grasp with parameters")
    _, r = await call("subscribe", params={"topics": ["robot"]})
    expect(error_code(r) is not None, f"subscribe over HTTP should be refused: {r}")
    status, body = await asyncio.to_thread(http_request, port, "POST", "/api/rpc", "x" * (MAX_MESSAGE_BYTES + 1024))
    expect(status == 413, f"POST body > 64 KiB: HTTP {status}, expected 413")
    status, _ = await asyncio.to_thread(http_request, port, "GET", "/api/rpc")
    expect(status == 405, f"GET /api/rpc: HTTP {status}, expected 405")

    # JSON-RPC 2.0: a notification (no id) gets no response. Not in B3 explicitly: a warning only.
    status, body = await asyncio.to_thread(http_request, port, "POST", "/api/rpc",
                                           '{"jsonrpc":"2.0","method":"status"}')
    if status == 200 and body.strip():
        ctx.warn("POST /api/rpc with a notification (no \"id\") is answered with a response "
                 "(\"id\":null); JSON-RPC 2.0 says notifications get no reply (e.g. HTTP 204)")
    note("error codes: -32001 (no/wrong token), -32700, -32600 (batch, bad envelope), -32601, -32602")


ALLOWED_ORIGIN = "https://app.foxglove.dev"


async def check_host_and_origin(ctx: Context) -> None:
    port = ctx.port
    req = lambda *a, **k: asyncio.to_thread(http_request, port, *a, **k)  # noqa: E731
    status_body = '{"jsonrpc":"2.0","id":1,"method":"status"}'

    status, _ = await req("GET", "/healthz", headers={"Host": f"evil.example:{port}"})
    expect(status == 403, f"GET /healthz with Host evil.example:{port}: HTTP {status}, expected 403")
    status, _ = await req("GET", "/api/status", headers={"Host": "evil.example"})
    expect(status == 403, f"GET /api/status with Host evil.example: HTTP {status}, expected 403")
    status, _ = await req("POST", "/api/rpc", status_body, headers={"Host": f"evil.example:{port}"})
    expect(status == 403, f"POST /api/rpc with a forged Host: HTTP {status}, expected 403")
    status, _ = await req("GET", "/healthz", headers={"Host": f"localhost:{port}"})
    expect(status == 200, f"GET /healthz with Host localhost:{port}: HTTP {status}, expected 200")

    status, _ = await req("POST", "/api/rpc", status_body, headers={"Origin": "http://evil.example"})
    expect(status == 403, f"POST /api/rpc with Origin http://evil.example: HTTP {status}, expected 403")
    status, body = await req("POST", "/api/rpc", status_body, headers={"Origin": f"http://127.0.0.1:{port}"})
    expect(status == 200 and b'"result"' in body,
           f"POST /api/rpc with same-origin Origin: HTTP {status} {body[:200]!r}")
    # server.allowed_origins: exactly that origin passes; the token rule for motion is unchanged.
    status, body = await req("POST", "/api/rpc", status_body, headers={"Origin": ALLOWED_ORIGIN})
    expect(status == 200 and b'"result"' in body,
           f"POST /api/rpc with the allowed Origin {ALLOWED_ORIGIN}: HTTP {status} {body[:200]!r}")
    grasp_body = '{"jsonrpc":"2.0","id":2,"method":"start_grasp","params":{}}'
    status, body = await req("POST", "/api/rpc", grasp_body, headers={"Origin": ALLOWED_ORIGIN})
    expect(status == 401 or b'"error"' in body,
           f"start_grasp from the allowed Origin without a token: HTTP {status} {body[:200]!r}")
    for near in (ALLOWED_ORIGIN + ".evil.example", ALLOWED_ORIGIN + ":443", "http://app.foxglove.dev",
                 ALLOWED_ORIGIN.upper()):
        status, _ = await req("POST", "/api/rpc", status_body, headers={"Origin": near})
        expect(status == 403, f"POST /api/rpc with Origin {near}: HTTP {status}, expected 403")
    ws = await websockets.connect(ctx.server.root_ws_url, origin=ALLOWED_ORIGIN,
                                  subprotocols=["foxglove.websocket.v1"], open_timeout=10)
    await ws.close()

    # WebSocket upgrades.
    try:
        ws = await websockets.connect(ctx.server.ws_url, origin="http://evil.example", open_timeout=10)
        await ws.close()
        raise CheckFailed("WebSocket upgrade with Origin http://evil.example was accepted")
    except websockets.exceptions.InvalidStatusCode as e:
        expect(e.status_code == 403, f"WebSocket upgrade with a foreign Origin: HTTP {e.status_code}, expected 403")
    try:
        ws = await websockets.connect(ctx.server.root_ws_url, origin="http://evil.example",
                                      subprotocols=["foxglove.websocket.v1"], open_timeout=10)
        await ws.close()
        raise CheckFailed("Foxglove upgrade with Origin http://evil.example was accepted")
    except websockets.exceptions.InvalidStatusCode as e:
        expect(e.status_code == 403, f"Foxglove upgrade with a foreign Origin: HTTP {e.status_code}, expected 403")
    raw = StalledClient(port, headers={"Host": f"evil.example:{port}"})
    try:
        status = await asyncio.to_thread(raw.handshake)
    finally:
        raw.close()
    expect(status == 403, f"WebSocket upgrade with Host evil.example:{port}: HTTP {status}, expected 403")
    c = await RpcClient.connect(ctx.server.ws_url, "same-origin", origin=f"http://127.0.0.1:{port}")
    try:
        expect_result(await c.call("status"), "status over a same-origin WebSocket")
    finally:
        await c.close()
    note("forged Host → 403 (HTTP and upgrade); foreign Origin → 403 (POST, /ws, Foxglove); same origin and the allowed one OK")


async def check_ws_auth_and_control(ctx: Context) -> None:
    port, token = ctx.port, ctx.server.token
    await ctx.ready("the authentication scenario")
    a = await RpcClient.connect(ctx.server.ws_url, "A")
    b = await RpcClient.connect(ctx.server.ws_url, "B")
    c = await RpcClient.connect(ctx.server.ws_url, "C (never authenticates)")
    try:
        for m in MOTION_METHODS:
            expect_error(await a.call(m), UNAUTHORIZED, f"{m} before authenticate")
        expect_error(await a.call("authenticate", {"token": "wrong-" + token}), UNAUTHORIZED,
                     "authenticate with a wrong token")
        expect_error(await a.call("authenticate", {}), INVALID_PARAMS, "authenticate without a token")
        expect_error(await a.call("start_grasp"), UNAUTHORIZED, "start_grasp after a failed authenticate")
        ra = await a.authenticate(token)
        expect(ra.get("authenticated") is True, f"authenticate result: {ra}")
        expect(ra.get("controller") is True, f"the first authenticated session should control: {ra}")
        rb = await b.authenticate(token)
        expect(rb.get("authenticated") is True and rb.get("controller") is False,
               f"a second authenticated session should not control: {rb}")

        # The controller starts; a second start is not allowed in FOLLOWING; home is refused
        # for safety while moving; B may not start but may abort.
        r = expect_result(await a.call("start_grasp"), "A start_grasp")
        expect(r.get("accepted") is True and r.get("task_state") == "FOLLOWING",
               f"start_grasp result: {r}")
        expect_error(await a.call("start_grasp"), NOT_ALLOWED, "second start_grasp while FOLLOWING")
        expect_error(await a.call("home"), REFUSED_FOR_SAFETY, "home while the task moves the arm")
        expect_error(await b.call("start_grasp"), NOT_ALLOWED, "start_grasp from a non-controlling session")
        expect_error(await b.call("reset"), NOT_ALLOWED, "reset from a non-controlling session")
        r = expect_result(await b.call("abort"), "abort from the non-controlling session B")
        expect(r.get("task_state") == "ABORTED", f"B's abort: {r}")
        await wait_task_state(port, "ABORTED", 5)

        r = expect_result(await a.call("reset"), "A reset after abort")
        expect(r.get("task_state") == "IDLE", f"reset result: {r}")
        r = expect_result(await a.call("start_grasp"), "A start_grasp again")
        expect(r.get("task_state") == "FOLLOWING", f"start_grasp result: {r}")
        expect_error(await c.call("reset"), UNAUTHORIZED, "reset from an unauthenticated session")
        r = expect_result(await c.call("abort"), "abort from an unauthenticated session")
        expect(r.get("task_state") == "ABORTED", f"C's abort: {r}")
        await wait_task_state(port, "ABORTED", 5)

        # The bearer token over HTTP while A controls (B3: one controlling session): advisory.
        _, r = await asyncio.to_thread(http_rpc, port, "reset", None, token)
        if "result" in r:
            ctx.warn("POST /api/rpc with the bearer token is accepted for a motion command (reset) while "
                     "a WebSocket session controls the robot: HTTP bypasses the single-controller rule")
        else:
            expect_result(await a.call("reset"), "A reset")
        await wait_task_state(port, "IDLE", 5)

        # Control passes on when the controller leaves.
        await a.close()
        a = None
        deadline = time.monotonic() + 5
        while True:
            r = await b.call("reset")
            if "result" in r:
                break
            expect(time.monotonic() < deadline,
                   f"B did not get control within 5 s of the controller leaving: {r}")
            await asyncio.sleep(0.2)
        await wait_task_state(port, "IDLE", 5)
        note("-32001 before/with wrong token; controller=first session; -32002 second start and "
             "non-controller; -32003 home while moving; abort by anyone; control passes on disconnect")
    finally:
        await close_all([a, b, c])
        await ensure_idle(ctx.server)


async def flood_status(client: RpcClient, n: int) -> tuple[int, int, int, float]:
    """Sends n status requests back to back; (results, rate limited, other errors, seconds)."""
    loop = asyncio.get_running_loop()
    futs = []
    texts = []
    for _ in range(n):
        rid = client._new_id()
        fut = loop.create_future()
        client._pending[rid] = fut
        futs.append((rid, fut))
        texts.append(json.dumps({"jsonrpc": "2.0", "id": rid, "method": "status"}))
    t0 = time.monotonic()
    for text in texts:
        await client.send_raw(text)
    unmatched_limited = unmatched_other = 0
    deadline = time.monotonic() + 20
    while True:
        while not client.unmatched.empty():  # errors without our id (the server's -32004)
            if error_code(client.unmatched.get_nowait()) == RATE_LIMITED:
                unmatched_limited += 1
            else:
                unmatched_other += 1
        done = [f.result() for _, f in futs if f.done() and not f.exception()]
        by_id_limited = sum(1 for r in done if error_code(r) == RATE_LIMITED)
        answered = sum(1 for r in done if "result" in r)
        limited = unmatched_limited + by_id_limited
        other = unmatched_other + len(done) - answered - by_id_limited
        if answered + limited + other >= n or time.monotonic() > deadline:
            break
        await asyncio.sleep(0.05)
    seconds = time.monotonic() - t0
    for rid, _ in futs:
        client._pending.pop(rid, None)
    return answered, limited, other, seconds


async def check_hostile_input(ctx: Context) -> None:
    port = ctx.port
    before = await asyncio.to_thread(http_status, port)
    h = await RpcClient.connect(ctx.server.ws_url, "hostile")
    big = None
    try:
        # Deep nesting (small message): parse error, connection still usable.
        await h.send_raw("[" * 100 + "]" * 100)
        r = await h.next_unmatched()
        expect_error(r, PARSE_ERROR, "100-deep nested array")
        deep_params = '{"jsonrpc":"2.0","id":77,"method":"status","params":{"a":' + "[" * 100 + "]" * 100 + "}}"
        await h.send_raw(deep_params)
        r = await h.next_unmatched()
        expect_error(r, PARSE_ERROR, "a request with 100-deep params")
        expect_result(await h.call("status"), "status after deep nesting")
        # The cap is 32 levels: the envelope and params objects are 2, so 30 arrays pass, 31 do not.
        ok_doc = '{"jsonrpc":"2.0","id":78,"method":"status","params":{"a":' + "[" * 30 + "]" * 30 + "}}"
        await h.send_raw(ok_doc)  # sent raw: its reply (id 78) arrives in `unmatched`
        got = await h.next_unmatched()
        expect("result" in got and got.get("id") == 78, f"a request nested 32 deep should be accepted: {got}")
        await h.send_raw('{"jsonrpc":"2.0","id":79,"method":"status","params":{"a":' + "[" * 31 + "]" * 31 + "}}")
        expect_error(await h.next_unmatched(), PARSE_ERROR, "a request nested 33 deep")

        # Binary garbage: an error, connection usable.
        await h.send_raw(os.urandom(256))
        r = await h.next_unmatched()
        expect(error_code(r) is not None, f"binary garbage should give an error response: {r}")
        await h.send_raw("\x00\x01garbage{{{")
        expect_error(await h.next_unmatched(), PARSE_ERROR, "text garbage")
        expect_result(await h.call("status"), "status after garbage")

        # Flood: 200 status requests at once → some rate limited; fine again after 2 s.
        answered, limited, other, flood_s = await flood_status(h, 200)
        expect(answered + limited + other == 200,
               f"flood: only {answered + limited + other} of 200 requests answered "
               f"({answered} results, {limited} rate limited, {other} other)")
        expect(limited > 0, f"flood of 200 status requests: no -32004 (rate limited) error ({answered} answered)")
        expect(other == 0, f"flood: {other} unexpected error responses")
        note(f"flood of 200: {answered} answered, {limited} rate limited (-32004) in {flood_s:.2f} s")
        ctx.figures["flood"] = {"requests": 200, "answered": answered, "rate_limited": limited,
                                "seconds": round(flood_s, 3)}
        await asyncio.sleep(2.0)
        expect_result(await h.call("status"), "status 2 s after the flood")
        for _ in range(5):
            expect_result(await h.call("status"), "status requests after the flood")

        # Oversize text frame: WebSocket close 1009 (a separate connection).
        big = await RpcClient.connect(ctx.server.ws_url, "oversize")
        await big.send_raw(json.dumps({"jsonrpc": "2.0", "id": 1, "method": "status",
                                       "params": {"pad": "x" * (MAX_MESSAGE_BYTES + 4096)}}))
        try:
            await asyncio.wait_for(big.closed.wait(), 10)
        except asyncio.TimeoutError:
            raise CheckFailed("a 68 KiB text frame did not close the connection within 10 s") from None
        expect(big.close_code == 1009, f"oversize frame: close code {big.close_code}, expected 1009")
        note("oversize frame → close 1009")
        expect_result(await h.call("status"), "status on another connection after the oversize frame")
    finally:
        await close_all([h, big])
    after = await asyncio.to_thread(http_status, port)
    expect(after["task_state"] == before["task_state"],
           f"hostile input changed the task state: {before['task_state']} → {after['task_state']}")
    expect(after["operating_state"]["state"] == before["operating_state"]["state"],
           f"hostile input changed the operating state: {before['operating_state']} → {after['operating_state']}")
    status, _ = await asyncio.to_thread(http_request, port, "GET", "/healthz")
    expect(status == 200, f"/healthz after hostile input: HTTP {status}")
    expect(ctx.server.alive(), "the server died")


async def check_subscribe(ctx: Context) -> None:
    s = await RpcClient.connect(ctx.server.ws_url, "subscriber")
    try:
        r = expect_result(await s.call("subscribe", {"topics": ["*"], "rate_hz": 50}), "subscribe *")
        expect(sorted(r.get("topics", [])) == sorted(ALL_TOPICS), f"subscribe * result topics: {r}")
        t0 = time.monotonic()
        await s.wait_telemetry(TELEMETRY_TOPICS + ["scene"], 10)
        first_all_s = time.monotonic() - t0
        counts0 = dict(s.telemetry)
        await asyncio.sleep(2.0)
        counts1 = dict(s.telemetry)
        rates = {t: round((counts1.get(t, 0) - counts0.get(t, 0)) / 2.0, 1) for t in TELEMETRY_TOPICS}
        expect(s.telemetry["scene"] == 1, f"scene should come exactly once, got {s.telemetry['scene']}")

        robot = s.last("robot")["data"]
        expect(len(robot["measured_js"]["position"]) == 6, f"robot telemetry: {json.dumps(robot)[:200]}")
        expect("operating_state" in robot, "robot telemetry lacks operating_state")
        needle = s.last("needle")["data"]
        expect("tracked" in needle, f"needle telemetry: {json.dumps(needle)[:200]}")
        task = s.last("task")["data"]
        expect(task.get("state") in {"IDLE", "FOLLOWING", "APPROACHING", "GRASPING", "RETURNING", "DONE",
                                     "ABORTED", "FAULT"}, f"task telemetry: {json.dumps(task)[:200]}")
        timing = s.last("timing")["data"]
        expect("threads" in timing and "glass_to_servo_ms" in timing, f"timing telemetry: {json.dumps(timing)[:300]}")
        camera = s.last("camera")["data"]
        jpeg = base64.b64decode(camera.get("left_jpeg", ""))
        expect(jpeg[:2] == b"\xff\xd8", "camera telemetry: left_jpeg is not a base64 JPEG")
        scene = s.last("scene")["data"]
        expect("planes_R" in scene, f"scene telemetry: {json.dumps(scene)[:200]}")

        expect_error(await s.call("subscribe", {"topics": ["no_such_topic"]}), INVALID_PARAMS,
                     "subscribe to an unknown topic")
        expect_error(await s.call("subscribe", {"topics": ["robot"], "rate_hz": 1000}), INVALID_PARAMS,
                     "subscribe with rate_hz 1000")
        expect_error(await s.call("subscribe", {}), INVALID_PARAMS, "subscribe without topics")
        expect_error(await s.call("subscribe", {"topics": "robot"}), INVALID_PARAMS, "topics not a list")

        # Partial unsubscribe: the result should describe what is left (advisory).
        r = expect_result(await s.call("unsubscribe", {"topics": ["camera", "timing"]}), "unsubscribe camera,timing")
        left = r.get("topics")
        if left != sorted(["robot", "needle", "task"]) and sorted(left or []) != sorted(["robot", "needle", "task"]):
            ctx.warn(f"unsubscribe result lists {left!r}; expected the remaining topics "
                     "[\"needle\",\"robot\",\"task\"] (server.cc builds a vector of empty strings)")
        await asyncio.sleep(0.3)
        c0 = dict(s.telemetry)
        await asyncio.sleep(1.0)
        expect(s.telemetry["camera"] == c0.get("camera", 0) and s.telemetry["timing"] == c0.get("timing", 0),
               "camera/timing telemetry kept coming after unsubscribe")
        expect(s.telemetry["robot"] > c0.get("robot", 0), "robot telemetry stopped after unsubscribing others")
        expect_result(await s.call("unsubscribe", {"topics": ["*"]}), "unsubscribe *")
        await asyncio.sleep(0.3)
        c0 = sum(s.telemetry.values())
        await asyncio.sleep(1.0)
        expect(sum(s.telemetry.values()) == c0, "telemetry kept coming after unsubscribe *")

        ctx.figures["subscribe"] = {"first_message_of_every_topic_s": round(first_all_s, 3),
                                    "rates_hz_at_50": rates, "message_bytes": {
                                        t: len(s.last_raw[t]) for t in ALL_TOPICS if t in s.last_raw}}
        note(f"all topics within {first_all_s:.2f} s; rates at 50 Hz: {rates}")
    finally:
        await s.close()


async def watch_stalled(stalled: StalledClient, give_up_s: float,
                        on_poll: Optional[Callable[[], None]] = None) -> Optional[float]:
    """Seconds from the handshake until the server dropped the stalled client (None: never)."""
    while True:
        elapsed = time.monotonic() - stalled.opened_at
        if await asyncio.to_thread(stalled.dropped_by_server):
            return elapsed
        if elapsed > give_up_s:
            return None
        if on_poll:
            on_poll()
        await asyncio.sleep(0.25)


async def check_stalled_client(ctx: Context) -> None:
    watcher = await RpcClient.connect(ctx.server.ws_url, "healthy watcher")
    stalled = StalledClient(ctx.port, rcvbuf=4096)
    try:
        expect_result(await watcher.call("subscribe", {"topics": ["robot", "task"], "rate_hz": 20}),
                      "watcher subscribe")
        status = await asyncio.to_thread(stalled.handshake)
        expect(status == 101, f"raw WebSocket handshake: HTTP {status}")
        stalled.subscribe_all(50)
        start_count = watcher.telemetry["robot"]
        samples: list[tuple[float, int]] = []  # (t, watcher robot count)
        record = lambda: samples.append((time.monotonic(), watcher.telemetry["robot"]))  # noqa: E731
        record()
        # Watch past the limit so that a late disconnect is reported with its real time.
        dropped_after = await watch_stalled(stalled, 40.0, record)
        record()
        got = watcher.telemetry["robot"] - start_count
        watched_s = samples[-1][0] - samples[0][0]
        # Longest time the healthy client went without a new robot message (a figure).
        gap, last_t, last_n = 0.0, samples[0][0], samples[0][1]
        for t, n in samples[1:]:
            if n > last_n:
                last_t, last_n = t, n
            gap = max(gap, t - last_t)
        half = [n for t, n in samples if t >= samples[0][0] + watched_s / 2]
        ctx.figures["stalled_client"] = {
            "disconnected_after_s": None if dropped_after is None else round(dropped_after, 2),
            "watcher_robot_messages_meanwhile": got,
            "watcher_robot_rate_hz": round(got / max(watched_s, 1e-3), 1),
            "watcher_longest_gap_s": round(gap, 2)}
        drained = await asyncio.to_thread(stalled.drain, 5.0) if dropped_after is not None else None
        if drained:
            ctx.figures["stalled_client"]["drained"] = drained
        expect(not watcher.closed.is_set(), f"the healthy client was disconnected (code {watcher.close_code})")
        expect(got > 0 and len(half) >= 2 and half[-1] > half[0],
               f"the healthy client stopped receiving telemetry while another client was stalled "
               f"({got} robot messages in {watched_s:.1f} s)")
        expect(dropped_after is not None,
               "the stalled client (subscribed to *, never reading) was still connected after 40 s")
        note(f"stalled client dropped after {dropped_after:.1f} s; healthy client got {got} robot "
             f"messages meanwhile (longest gap {gap:.2f} s); drained after drop: {drained}")
        expect(dropped_after <= STALLED_DISCONNECT_LIMIT_S,
               f"the stalled client was dropped only after {dropped_after:.1f} s (expected within "
               f"~{STALLED_DISCONNECT_LIMIT_S:.0f} s: its queue is full for 5 s → disconnect)")
    finally:
        stalled.close()
        await watcher.close()


async def check_grasp_under_load(ctx: Context, n_clients: int = 40) -> None:
    server = ctx.server
    await ctx.ready("the loaded grasp")
    rss_before = server.rss_bytes()
    cpu_before = server.cpu_seconds()
    controller = prober = None
    probe: Optional[RttProbe] = None
    readers: list[RpcClient] = []
    stalled = StalledClient(server.port, rcvbuf=4096)
    try:
        controller = await RpcClient.connect(server.ws_url, "controller")
        auth = await controller.authenticate(server.token)
        expect(auth.get("controller") is True, f"the controller session does not control: {auth}")
        readers = list(await asyncio.gather(*(RpcClient.connect(server.ws_url, f"reader{i}", track_age=True)
                                              for i in range(n_clients))))
        subs = await asyncio.gather(*(r.call("subscribe", {"topics": ["*"], "rate_hz": 50}) for r in readers))
        for i, s in enumerate(subs):
            expect_result(s, f"reader{i} subscribe")
        expect(await asyncio.to_thread(stalled.handshake) == 101, "stalled client handshake failed")
        stalled.subscribe_all(50)
        prober = await RpcClient.connect(server.ws_url, "prober")
        await asyncio.sleep(1.0)
        probe = RttProbe(prober, server, 0.1)
        probe.start()

        n_events = len(controller.events)
        t0 = time.monotonic()
        r = expect_result(await controller.call("start_grasp"), "start_grasp under load")
        expect(r.get("task_state") == "FOLLOWING", f"start_grasp result: {r}")
        t_done, finished = await controller.wait_event(lambda e: e.get("type") == "task_finished", 60, n_events)
        grasp_s = t_done - t0
        transitions = [(round(t - t0, 3), e.get("from"), e.get("to")) for t, e in controller.events[n_events:]
                       if e.get("type") == "task_state"]
        rtt = await probe.stop()
        await asyncio.sleep(0.5)
        rss_after = server.rss_bytes()
        cpu_after = server.cpu_seconds()

        totals = collections.Counter()
        for rd in readers:
            totals.update(rd.telemetry)
        starving = [rd.name for rd in readers if any(rd.telemetry[t] == 0 for t in TELEMETRY_TOPICS)]
        closed = [f"{rd.name} (code {rd.close_code})" for rd in readers if rd.closed.is_set()]
        ages = [a for rd in readers for a in rd.robot_age_s]
        timing = timing_figures(readers[0].last("timing")) if readers else None
        stalled_state = stalled.server_side_state()
        ctx.figures["grasp_under_load"] = {
            "clients": n_clients, "stalled_clients": 1,
            "outcome": finished.get("outcome"),
            "start_to_task_finished_s": round(grasp_s, 3),
            "transitions_s": transitions,
            "status_rtt": rtt,
            "rss_mib": {"before": rss_before and round(rss_before / MIB, 1),
                        "after": rss_after and round(rss_after / MIB, 1),
                        "max_during": round(probe.rss_max / MIB, 1)},
            "server_cpu_s": (round(cpu_after - cpu_before, 2) if cpu_before is not None and cpu_after is not None
                             else None),
            "telemetry_messages_total": dict(totals),
            "telemetry_mib_total": round(sum(rd.telemetry_bytes for rd in readers) / MIB, 1),
            "robot_telemetry_age": summary_ms(ages),
            "stalled_client_server_side_state": stalled_state,
            "pipeline_timing": timing,
        }
        note(f"outcome {finished.get('outcome')} after {grasp_s:.2f} s; status RTT median "
             f"{rtt.get('median_ms')} ms p99 {rtt.get('p99_ms')} ms max {rtt.get('max_ms')} ms "
             f"({rtt.get('count')} samples); RSS {rss_before and rss_before / MIB:.0f} → "
             f"{rss_after and rss_after / MIB:.0f} MiB")
        if finished.get("outcome") != "grasped":
            st = await asyncio.to_thread(http_status, server.port)
            raise CheckFailed(f"task_finished outcome {finished.get('outcome')!r} (expected grasped): "
                              f"{finished}; transitions {transitions}; operating_state now "
                              f"{st['operating_state']}; control thread timing "
                              f"{json.dumps((timing or {}).get('threads', {}).get('control'))}")
        expect(not closed, f"subscribed clients were disconnected: {closed[:5]}")
        expect(not starving, f"clients missing a telemetry topic: {starving[:5]}")
        expect(rtt.get("count", 0) > 0, f"no status round trip succeeded during the grasp ({rtt})")
        expect(rss_after is not None and rss_after < MEMORY_LIMIT_BYTES,
               f"server RSS {rss_after} bytes ≥ {MEMORY_LIMIT_BYTES / GIB:.0f} GiB")
    finally:
        if probe is not None:
            await probe.stop()
        stalled.close()
        if controller is not None and not controller.closed.is_set():
            try:
                st = await asyncio.to_thread(http_status, server.port)
                if st["task_state"] in MOVING_STATES:
                    await controller.call("abort")
                await controller.call("reset")
            except (CheckFailed, ConnectionError, websockets.exceptions.WebSocketException):
                pass
        await close_all([controller, prober] + readers)
        await ensure_idle(server)


async def fox_recv_json(ws, timeout_s: float = 5.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        msg = await asyncio.wait_for(ws.recv(), max(0.05, deadline - time.monotonic()))
        if isinstance(msg, str):
            return json.loads(msg)


def parse_fox_message_data(frame: bytes) -> tuple[int, int, int, bytes]:
    """(opcode, subscription id, timestamp ns, payload) of a Foxglove binary server message."""
    expect(len(frame) >= 13, f"Foxglove binary frame too short ({len(frame)} bytes)")
    opcode = frame[0]
    sid, ns = struct.unpack("<IQ", frame[1:13])
    return opcode, sid, ns, frame[13:]


async def fox_collect(ws, seconds: float) -> tuple[collections.Counter, dict, list[dict]]:
    """Binary frames per subscription id, the last payload per id, and text messages, for `seconds`."""
    counts: collections.Counter = collections.Counter()
    last: dict[int, tuple[int, int, bytes]] = {}
    texts: list[dict] = []
    deadline = time.monotonic() + seconds
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return counts, last, texts
        try:
            msg = await asyncio.wait_for(ws.recv(), left)
        except asyncio.TimeoutError:
            return counts, last, texts
        if isinstance(msg, bytes):
            opcode, sid, ns, payload = parse_fox_message_data(msg)
            counts[sid] += 1
            last[sid] = (opcode, ns, payload)
        else:
            texts.append(json.loads(msg))


FOXGLOVE_REQUIRED_SCHEMAS = {"foxglove.CompressedImage", "foxglove.FrameTransforms", "foxglove.PoseInFrame",
                             "foxglove.Log"}


async def fox_connect(ctx: Context, subprotocol: str = "foxglove.websocket.v1") -> tuple[Any, dict, dict]:
    """Connects with a Foxglove subprotocol; checks serverInfo then advertise; returns
    (ws, serverInfo, {topic: channel})."""
    ws = await websockets.connect(ctx.server.root_ws_url, subprotocols=[subprotocol], max_size=None,
                                  compression=None, open_timeout=10)
    try:
        expect(ws.subprotocol == subprotocol, f"offered {subprotocol}, server chose {ws.subprotocol!r}")
        info = await fox_recv_json(ws)
        expect(info.get("op") == "serverInfo", f"first message should be serverInfo: {json.dumps(info)[:300]}")
        adv = await fox_recv_json(ws)
        expect(adv.get("op") == "advertise", f"second message should be advertise: {json.dumps(adv)[:300]}")
        return ws, info, {c["topic"]: c for c in adv.get("channels", [])}
    except BaseException:
        await ws.close()
        raise


async def check_foxglove_handshake(ctx: Context) -> None:
    ws, _, _ = await fox_connect(ctx, "foxglove.sdk.v1")
    await ws.close()
    ws, info, channels = await fox_connect(ctx, "foxglove.websocket.v1")
    try:
        expect("json" in info.get("supportedEncodings", []), f"serverInfo.supportedEncodings: {info}")
        schemas = {c.get("schemaName") for c in channels.values()}
        expect(FOXGLOVE_REQUIRED_SCHEMAS <= schemas,
               f"advertised schemas lack {sorted(FOXGLOVE_REQUIRED_SCHEMAS - schemas)}")
        for c in channels.values():
            expect(c.get("encoding") == "json" and isinstance(c.get("id"), int),
                   f"channel without json encoding or integer id: {c}")
        expect("/tf" in channels and "/camera/left/image" in channels, f"channels: {sorted(channels)}")
        note(f"both subprotocols; serverInfo; advertise with {len(channels)} channels: {sorted(schemas)}")
    finally:
        await ws.close()


async def check_foxglove_subscribe(ctx: Context) -> None:
    ws, _, channels = await fox_connect(ctx)
    try:
        tf_id, image_id = channels["/tf"]["id"], channels["/camera/left/image"]["id"]
        # Subscription ids are the client's, distinct from the channel ids.
        SID_TF, SID_IMAGE = 1001, 1002
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": SID_TF, "channelId": tf_id}, {"id": SID_IMAGE, "channelId": image_id}]}))
        counts, last, texts = await fox_collect(ws, 4.0)
        ctx.figures["foxglove"] = {"frames_in_4s": {str(k): v for k, v in counts.items()},
                                   "texts": [t for t in texts][:3]}
        expect(counts[SID_TF] > 0 and counts[SID_IMAGE] > 0,
               f"no Foxglove message data within 4 s of subscribing to /tf (subscription {SID_TF}, channel "
               f"{tf_id}) and /camera/left/image (subscription {SID_IMAGE}, channel {image_id}): binary "
               f"frames per subscription {dict(counts)}, text messages {texts[:3]}")
        opcode, ns, payload = last[SID_TF]
        expect(opcode == 0x01, f"/tf frame opcode {opcode:#x}, expected 0x01")
        expect(abs(ns / 1e9 - time.time()) < 60, f"/tf frame timestamp {ns} ns is not wall time")
        tf = json.loads(payload)
        expect(isinstance(tf.get("transforms"), list) and tf["transforms"], f"/tf payload: {payload[:200]!r}")
        opcode, ns, payload = last[SID_IMAGE]
        expect(opcode == 0x01, f"image frame opcode {opcode:#x}")
        img = json.loads(payload)
        expect(img.get("format") == "jpeg", f"image format {img.get('format')!r}, expected jpeg")
        expect(base64.b64decode(img.get("data", ""))[:2] == b"\xff\xd8", "image data is not a base64 JPEG")
        note(f"frames in 4 s: /tf {counts[SID_TF]}, image {counts[SID_IMAGE]}")

        await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [SID_TF, SID_IMAGE]}))
        await fox_collect(ws, 0.5)  # in flight
        counts, _, _ = await fox_collect(ws, 1.5)
        expect(sum(counts.values()) == 0, f"binary frames after unsubscribe: {dict(counts)}")
    finally:
        await ws.close()


async def check_foxglove_malformed(ctx: Context) -> None:
    ws, _, _ = await fox_connect(ctx)
    try:
        for what, message in [("text that is not JSON", "this is not json"),
                              ("JSON without op", json.dumps({"subscriptions": []})),
                              ("subscribe without subscriptions", json.dumps({"op": "subscribe"})),
                              ("subscribe to an unknown channel",
                               json.dumps({"op": "subscribe", "subscriptions": [{"id": 5, "channelId": 9999}]})),
                              ("an unsupported op", json.dumps({"op": "no_such_op"})),
                              ("a float subscription id",
                               json.dumps({"op": "subscribe", "subscriptions": [{"id": 1e20, "channelId": 3}]})),
                              ("65 subscriptions in one message",
                               json.dumps({"op": "subscribe", "subscriptions": [
                                   {"id": i, "channelId": 7} for i in range(65)]})),
                              ("100-deep nesting", "[" * 100 + "]" * 100)]:
            await ws.send(message)
            status = await fox_recv_json(ws)
            expect(status.get("op") == "status", f"{what} should give a status op, got {status}")
        # A session holds at most 64 subscriptions.
        for first in (0, 64):
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": first + i, "channelId": 7} for i in range(64)]}))
        status = await fox_recv_json(ws)
        expect(status.get("op") == "status" and "more than 64" in status.get("message", ""),
               f"the 65th subscription of a session should give a status op, got {status}")
        await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": list(range(128))}))
        await ws.send(os.urandom(64))
        status = await fox_recv_json(ws)
        expect(status.get("op") == "status", f"a binary client message should give a status op, got {status}")
        note("malformed, unknown op/channel, float id, too many subscriptions, deep nesting, binary "
             "→ status; connection kept")
    finally:
        await ws.close()


async def check_still_healthy(ctx: Context) -> None:
    status, _ = await asyncio.to_thread(http_request, ctx.port, "GET", "/healthz")
    expect(status == 200, f"/healthz at the end: HTTP {status}")
    rss = ctx.server.rss_bytes()
    ctx.figures["rss_mib_end"] = rss and round(rss / MIB, 1)
    expect(rss is not None and rss < MEMORY_LIMIT_BYTES, f"server RSS {rss}")


# ---------------------------------------------------------------------------------------------
# Runner.


class Runner:
    def __init__(self):
        self.results: list[dict] = []

    async def run(self, name: str, fn, *args, timeout_s: float = 60.0) -> bool:
        print(f"[ RUN  ] {name}", flush=True)
        t0 = time.monotonic()
        ok, message = False, ""
        try:
            await asyncio.wait_for(fn(*args), timeout_s)
            ok = True
        except CheckFailed as e:
            message = str(e)
        except asyncio.TimeoutError:
            message = f"did not finish within {timeout_s:.0f} s"
        except Exception as e:  # unexpected: show where
            message = f"{type(e).__name__}: {e}\n" + traceback.format_exc()
        dt = time.monotonic() - t0
        if ok:
            print(f"[  OK  ] {name} ({dt:.1f} s)", flush=True)
        else:
            print(f"[ FAIL ] {name} ({dt:.1f} s): {message}", flush=True)
        self.results.append({"name": name, "ok": ok, "seconds": round(dt, 2), "message": message[:2000]})
        return ok

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.results if not r["ok"]]


async def run_all(server: ServerProcess, runner: Runner, ctx: Context, clients: int) -> None:
    await runner.run("http: /healthz and /api/status", check_http_basics, ctx)
    await runner.run("http: /api/rpc error codes and auth", check_http_rpc_errors, ctx)
    await runner.run("http+ws: Host and Origin checks", check_host_and_origin, ctx)
    await runner.run("ws: hostile input (nesting, garbage, flood, oversize)", check_hostile_input, ctx)
    await runner.run("ws: subscribe to every topic", check_subscribe, ctx)
    await runner.run("ws: a stalled client is disconnected", check_stalled_client, ctx, timeout_s=70)
    await runner.run(f"ws: full grasp with {clients} clients + 1 stalled", check_grasp_under_load, ctx, clients,
                     timeout_s=100)
    await runner.run("ws: authentication, controller, abort", check_ws_auth_and_control, ctx)
    await runner.run("foxglove: subprotocols, serverInfo, advertise", check_foxglove_handshake, ctx)
    await runner.run("foxglove: subscribe → message data; unsubscribe stops it", check_foxglove_subscribe, ctx)
    await runner.run("foxglove: malformed messages → status", check_foxglove_malformed, ctx)
    await runner.run("server still healthy", check_still_healthy, ctx)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", required=True, help="path to needlepick")
    ap.add_argument("--clients", type=int, default=40, help="subscribed clients during the loaded grasp")
    ap.add_argument("--timeout", type=float, default=240.0, help="hard overall limit, s")
    args = ap.parse_args()

    # The shipped configuration, copied, with one allowed origin (the Foxglove web app's) so
    # that the Origin checks below see an allowed foreign origin pass and every other refused.
    config_copy = tempfile.TemporaryDirectory(prefix="needlepick_api_config_")
    shutil.copytree(pathlib.Path(__file__).resolve().parents[2] / "config",
                    pathlib.Path(config_copy.name) / "config")
    system_file = pathlib.Path(config_copy.name) / "config" / "system.sim.json"
    system = json.loads(system_file.read_text())
    system.setdefault("server", {})["allowed_origins"] = [ALLOWED_ORIGIN]
    system_file.write_text(json.dumps(system, indent=2))
    server = ServerProcess(os.path.abspath(args.binary), extra_args=("--config", str(system_file)))
    started = time.monotonic()

    def hard_timeout() -> None:
        print(f"FAIL: overall time limit of {args.timeout:.0f} s reached; killing the server", flush=True)
        server.kill_now()
        os._exit(2)

    watchdog = threading.Timer(args.timeout, hard_timeout)
    watchdog.daemon = True
    # SIGTERM/SIGINT to this script: stop the server on the way out.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(3))

    runner = Runner()
    ctx = Context(server)
    exit_code = 1
    try:
        try:
            server.start()
        except ServerError as e:
            print(f"FAIL: could not start the server: {e}", flush=True)
            return 2
        watchdog.start()
        print(f"server pid {server.pid} on {server.http_base} ({server.info.get('backend')})", flush=True)
        asyncio.run(run_all(server, runner, ctx, args.clients))
        exit_code = 1 if runner.failed else 0
    finally:
        rc = server.stop()
        watchdog.cancel()
        if server.port:  # it had started: its exit code is part of the contract
            if rc != 0:
                print(f"[ FAIL ] server exit code on SIGTERM: {rc} (expected 0)\n--- server stderr ---\n"
                      f"{server.stderr_tail()}", flush=True)
                exit_code = 1
            ctx.figures["server_exit_code"] = rc
            ctx.figures["wall_s"] = round(time.monotonic() - started, 1)
            print(json.dumps({"checks": {r["name"]: r["ok"] for r in runner.results},
                              "failed": [r["name"] for r in runner.failed],
                              "warnings": ctx.warnings,
                              "arm_recoveries": ctx.arm_recoveries,
                              "figures": ctx.figures}), flush=True)
    if runner.failed:
        print(f"{len(runner.failed)} of {len(runner.results)} checks failed: "
              + "; ".join(r["name"] for r in runner.failed), file=sys.stderr)
    return exit_code


if __name__ == "__main__":
    sys.exit(main())
