#!/usr/bin/python3
"""Benchmark of the real-time pipeline behind `needlepick run`, with and without network load.

    tests/perf/pipeline_bench.py --binary build/bin/needlepick [--clients 40] [--grasps 3]
    tests/perf/pipeline_bench.py --binary build/bin/needlepick --record-dir DIR [--grasps 10]

Runs twice, each time on a fresh server (127.0.0.1, ephemeral port):
  * "0 clients": only the controlling session and a `status` prober;
  * "K clients + 1 stalled": as well, K JSON-RPC clients subscribed to every topic at 50 Hz and
    reading at full rate, and one client that subscribes to everything and never reads (when the
    server drops it, a new one takes its place, so one is always there).
With --record-dir, the two runs are instead "0 clients" without and with `run --record
DIR/bench.mcap` (what recording costs the pipeline); the recording's own figures (messages,
drops, bytes) are reported from `status`.
In each run it performs N grasps back to back (start_grasp → task_finished, then reset) and
reports, per grasp, the time from start_grasp to task_finished and the outcome; the pipeline's
own figures from the `timing` topic at the end (cumulative since the server started: thread rates,
period mean/std/max, overruns, wake-up lateness, compute per thread, glass_to_servo_ms, queue
drops); status round trips; server RSS and CPU; telemetry delivered to the clients.

Prints one JSON object on stdout (progress on stderr). It is a benchmark: figures never fail it.
Exit 0 normally, 1 when a grasp never finished (or start_grasp stayed refused), 2 when the server
could not be started. Uses the helpers of tests/integration/api_protocol_test.py; needs only the
standard library and Debian's python3-websockets (10.x).
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import os
import pathlib
import platform
import signal
import statistics
import sys
import threading
import time
from typing import Optional

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "integration"))
import api_protocol_test as api  # noqa: E402  (the shared helpers)

MIB = 1024.0**2


def log(message: str) -> None:
    sys.stderr.write(f"[bench] {message}\n")
    sys.stderr.flush()


class StalledKeeper:
    """Keeps one stalled client connected: when the server drops it, opens another.
    Records how long each one lasted before the server dropped it."""

    def __init__(self, port: int):
        self.port = port
        self.current: Optional[api.StalledClient] = None
        self.lifetimes_s: list[float] = []
        self.opened = 0
        self._stop = asyncio.Event()
        self._task: Optional[asyncio.Task] = None

    async def _open(self) -> None:
        c = api.StalledClient(self.port, rcvbuf=4096)
        status = await asyncio.to_thread(c.handshake)
        if status != 101:
            c.close()
            raise RuntimeError(f"stalled client handshake: HTTP {status}")
        c.subscribe_all(50)
        self.current = c
        self.opened += 1

    async def start(self) -> None:
        await self._open()
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def _run(self) -> None:
        while not self._stop.is_set():
            c = self.current
            if c is not None and await asyncio.to_thread(c.dropped_by_server):
                self.lifetimes_s.append(time.monotonic() - c.opened_at)
                c.close()
                self.current = None
                try:
                    await self._open()
                except (OSError, RuntimeError) as e:
                    log(f"could not open a new stalled client: {e}")
            try:
                await asyncio.wait_for(self._stop.wait(), 0.25)
            except asyncio.TimeoutError:
                pass

    async def stop(self) -> dict:
        self._stop.set()
        if self._task:
            await self._task
        still = None
        if self.current is not None:
            still = round(time.monotonic() - self.current.opened_at, 2)
            self.current.close()
        return {"opened": self.opened,
                "dropped_by_server_after_s": [round(x, 2) for x in self.lifetimes_s],
                "still_connected_at_end_after_s": still}


def thread_table(timing: Optional[dict]) -> Optional[dict]:
    """The pipeline's per-thread figures, rounded."""
    if not timing:
        return None
    out = {}
    for name, t in (timing.get("threads") or {}).items():
        out[name] = {
            "rate_hz": round(t.get("rate_hz", 0.0), 2),
            "period_ms": {k: round(v, 4) for k, v in t.get("period_ms", {}).items()},
            "compute_ms": {k: round(v, 4) for k, v in t.get("compute_ms", {}).items()},
            "wakeup_late_max_ms": round(t.get("wakeup_late_max_ms", 0.0), 4),
            "overruns": t.get("overruns"),
            "iterations": t.get("iterations"),
        }
    return out


async def read_timing(client: api.RpcClient, timeout_s: float = 5.0) -> Optional[dict]:
    """Subscribes to `timing` just long enough to get one fresh message."""
    before = client.telemetry["timing"]
    r = await client.call("subscribe", {"topics": ["timing"], "rate_hz": 10})
    if "error" in r:
        return None
    deadline = time.monotonic() + timeout_s
    while client.telemetry["timing"] == before and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    await client.call("unsubscribe", {"topics": ["timing"]})
    msg = client.last("timing")
    return msg["data"] if msg else None


async def one_grasp(server: api.ServerProcess, controller: api.RpcClient, index: int,
                    timeout_s: float, recoveries: list[str]) -> dict:
    """Reset to IDLE (ENABLED, homed), start_grasp, wait for task_finished."""
    def told(what: str) -> None:
        recoveries.append(f"before grasp {index}: {what}")
        log(f"grasp {index}: {what}")

    # reset through the controlling session (it stays the controller for the whole run).
    st = await asyncio.to_thread(api.http_status, server.port)
    if st["task_state"] != "IDLE":
        if st["task_state"] in api.MOVING_STATES:
            await controller.call("abort")
        await controller.call("reset")
        await api.wait_task_state(server.port, "IDLE", 10)
    op = st["operating_state"]
    if not (op["state"] == "ENABLED" and op["is_homed"]):
        told(f"arm {op['state']} ({op.get('sub_state')!r}); enable + home")
        for _ in range(60):
            op = (await asyncio.to_thread(api.http_status, server.port))["operating_state"]
            if op["state"] == "ENABLED" and op["is_homed"]:
                break
            await controller.call("enable" if op["state"] != "ENABLED" else "home")
            await asyncio.sleep(0.5)

    st = await asyncio.to_thread(api.http_status, server.port)
    tracked = bool(st["needle"]["tracked"])
    if not tracked:
        log(f"grasp {index}: the needle is not tracked at start (just after a reset the fresh scene's "
            "needle may not be acquired yet; FOLLOWING holds until it is)")
    since = len(controller.events)
    t0 = time.monotonic()
    r = await controller.call("start_grasp")
    if "error" in r:
        return {"index": index, "outcome": None, "error": r["error"], "finished": False,
                "needle_tracked_at_start": tracked}
    try:
        t_done, ev = await controller.wait_event(lambda e: e.get("type") == "task_finished", timeout_s, since)
    except api.CheckFailed as e:
        return {"index": index, "outcome": None, "error": str(e), "finished": False}
    transitions = [[round(t - t0, 3), e.get("from"), e.get("to"), e.get("reason")]
                   for t, e in controller.events[since:] if e.get("type") == "task_state"]
    op_after = (await asyncio.to_thread(api.http_status, server.port))["operating_state"]
    logs = [e.get("message") for _, e in controller.events[since:] if e.get("type") == "log"]
    return {"index": index, "outcome": ev.get("outcome"), "finished_state": ev.get("state"),
            "reason": ev.get("reason"), "start_to_task_finished_s": round(t_done - t0, 3),
            "needle_tracked_at_start": tracked, "operating_state_after": op_after,
            "transitions_s": transitions, "log": logs[:20],
            "finished": True}


async def bench_run(binary: str, clients: int, stalled: bool, grasps: int, rate_hz: float,
                    grasp_timeout_s: float, record_path: Optional[str] = None) -> dict:
    label = f"{clients} clients + 1 stalled" if stalled else f"{clients} clients"
    if record_path:
        label += ", recording"
    server = api.ServerProcess(binary, extra_args=("--record", record_path) if record_path else ())
    log(f"--- {label}: starting the server")
    server.start()
    t_start = time.monotonic()
    result: dict = {"label": label, "clients": clients, "stalled_client": stalled}
    controller = prober = None
    readers: list[api.RpcClient] = []
    probe: Optional[api.RttProbe] = None
    keeper: Optional[StalledKeeper] = None
    recoveries: list[str] = []
    try:
        await api.ensure_ready(server, lambda what: recoveries.append(f"at start: {what}"))
        controller = await api.RpcClient.connect(server.ws_url, "controller")
        auth = await controller.authenticate(server.token)
        if not auth.get("controller"):
            raise RuntimeError(f"the bench's session does not control the robot: {auth}")
        readers = list(await asyncio.gather(*(api.RpcClient.connect(server.ws_url, f"reader{i}", track_age=True)
                                              for i in range(clients))))
        await asyncio.gather(*(r.call("subscribe", {"topics": ["*"], "rate_hz": rate_hz}) for r in readers))
        if stalled:
            keeper = StalledKeeper(server.port)
            await keeper.start()
        prober = await api.RpcClient.connect(server.ws_url, "prober")
        await asyncio.sleep(1.0)
        rss_before = server.rss_bytes()
        cpu_before = server.cpu_seconds()
        t_load = time.monotonic()
        probe = api.RttProbe(prober, server, 0.1)
        probe.start()

        per_grasp = []
        for i in range(grasps):
            g = await one_grasp(server, controller, i + 1, grasp_timeout_s, recoveries)
            per_grasp.append(g)
            log(f"{label}: grasp {i + 1}/{grasps}: outcome {g.get('outcome')} in "
                f"{g.get('start_to_task_finished_s')} s" + (f" ({g.get('error')})" if g.get("error") else ""))
            if not g["finished"]:
                break
        rtt = await probe.stop()
        rss_max = probe.rss_max
        probe = None
        load_s = time.monotonic() - t_load
        cpu_after = server.cpu_seconds()
        rss_after = server.rss_bytes()
        timing = await read_timing(controller)
        if record_path:
            status = await controller.call("status")
            result["recording"] = (status.get("result") or {}).get("recording")

        totals = collections.Counter()
        for rd in readers:
            totals.update(rd.telemetry)
        robot_rates = [rd.telemetry["robot"] / load_s for rd in readers] if readers else []
        times = [g["start_to_task_finished_s"] for g in per_grasp if g.get("outcome") == "grasped"]
        notes = []
        if any(not g.get("needle_tracked_at_start", True) for g in per_grasp):
            notes.append("some grasps started with the needle not tracked (just after a reset the fresh "
                         "scene's needle may not be acquired yet): those grasps hold in FOLLOWING until it is")
        result.update({
            "notes": notes,
            "grasps": per_grasp,
            "grasp_time_s_of_grasped": ({"median": round(statistics.median(times), 3), "min": min(times), "max": max(times)}
                             if times else None),
            "outcomes": dict(collections.Counter(str(g.get("outcome")) for g in per_grasp)),
            "pipeline": {
                "note": "cumulative since the server started (timing topic)",
                "threads": thread_table(timing),
                "glass_to_servo_ms": (timing or {}).get("glass_to_servo_ms"),
                "queues": (timing or {}).get("queues"),
            },
            "status_rtt": rtt,
            "server": {
                "rss_mib": {"before": rss_before and round(rss_before / MIB, 1),
                            "after": rss_after and round(rss_after / MIB, 1),
                            "max_during": round(rss_max / MIB, 1)},
                "cpu_s": (round(cpu_after - cpu_before, 2)
                          if cpu_before is not None and cpu_after is not None else None),
                "cpu_percent_of_one_core": (round(100.0 * (cpu_after - cpu_before) / load_s, 1)
                                            if cpu_before is not None and cpu_after is not None else None),
                "seconds": round(load_s, 2),
            },
            "clients_received": {
                "messages": dict(totals),
                "mib": round(sum(rd.telemetry_bytes for rd in readers) / MIB, 1),
                "robot_rate_hz_per_client": ({"min": round(min(robot_rates), 1),
                                              "median": round(statistics.median(robot_rates), 1)}
                                             if robot_rates else None),
                "robot_telemetry_age": api.summary_ms([a for rd in readers for a in rd.robot_age_s]),
                "disconnected": [rd.name for rd in readers if rd.closed.is_set()],
            },
            "arm_recoveries": recoveries,
        })
        if keeper is not None:
            result["stalled_clients"] = await keeper.stop()
            keeper = None
    finally:
        if probe is not None:
            await probe.stop()
        if keeper is not None:
            await keeper.stop()
        await api.close_all([controller, prober] + readers)
        result["server_exit_code"] = server.stop()
        result["wall_s"] = round(time.monotonic() - t_start, 1)
    return result


def comparison(runs: list[dict]) -> dict:
    """The headline figures side by side, keyed by run label."""
    def get(d, *path):
        for p in path:
            if not isinstance(d, dict):
                return None
            d = d.get(p)
        return d

    rows = {
        "grasp_time_median_s": ("grasp_time_s_of_grasped", "median"),
        "outcomes": ("outcomes",),
        "status_rtt_median_ms": ("status_rtt", "median_ms"),
        "status_rtt_p99_ms": ("status_rtt", "p99_ms"),
        "status_rtt_max_ms": ("status_rtt", "max_ms"),
        "control_rate_hz": ("pipeline", "threads", "control", "rate_hz"),
        "control_period_std_ms": ("pipeline", "threads", "control", "period_ms", "std"),
        "control_period_max_ms": ("pipeline", "threads", "control", "period_ms", "max"),
        "control_wakeup_late_max_ms": ("pipeline", "threads", "control", "wakeup_late_max_ms"),
        "control_overruns": ("pipeline", "threads", "control", "overruns"),
        "control_compute_max_ms": ("pipeline", "threads", "control", "compute_ms", "max"),
        "capture_period_max_ms": ("pipeline", "threads", "capture", "period_ms", "max"),
        "tracking_compute_mean_ms": ("pipeline", "threads", "tracking", "compute_ms", "mean"),
        "glass_to_servo_median_ms": ("pipeline", "glass_to_servo_ms", "median"),
        "glass_to_servo_p99_ms": ("pipeline", "glass_to_servo_ms", "p99"),
        "frame_drops": ("pipeline", "queues", "frames", "drops"),
        "perceived_drops": ("pipeline", "queues", "perceived", "drops"),
        "server_cpu_percent": ("server", "cpu_percent_of_one_core"),
        "server_rss_after_mib": ("server", "rss_mib", "after"),
        "recorded_messages": ("recording", "messages"),
        "recording_dropped": ("recording", "dropped"),
    }
    return {name: {r["label"]: get(r, *path) for r in runs} for name, path in rows.items()}


async def main_async(args) -> tuple[dict, int]:
    runs = []
    exit_code = 0
    if args.record_dir:
        os.makedirs(args.record_dir, exist_ok=True)
        configs = [(0, False, None), (0, False, os.path.join(os.path.abspath(args.record_dir), "bench.mcap"))]
    else:
        configs = [(0, False, None)] + ([(args.clients, True, None)] if args.clients >= 0 else [])
    for clients, stalled, record_path in configs:
        try:
            run = await bench_run(os.path.abspath(args.binary), clients, stalled, args.grasps, args.rate_hz,
                                  args.grasp_timeout, record_path)
        except api.ServerError as e:
            log(f"the server could not be started: {e}")
            return {"error": f"server could not be started: {e}", "runs": runs}, 2
        runs.append(run)
        if any(not g.get("finished") for g in run.get("grasps", [])) or len(run.get("grasps", [])) < args.grasps:
            exit_code = 1
    out = {
        "bench": "pipeline_bench",
        "binary": os.path.abspath(args.binary),
        "host": {"cpus": os.cpu_count(), "machine": platform.machine(), "load_avg_1m": round(os.getloadavg()[0], 2)},
        "grasps_per_run": args.grasps,
        "clients": args.clients,
        "rate_hz": args.rate_hz,
        "runs": {r["label"]: r for r in runs},
        "comparison": comparison(runs),
    }
    return out, exit_code


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", required=True, help="path to needlepick")
    ap.add_argument("--clients", type=int, default=40, help="subscribed clients in the loaded run")
    ap.add_argument("--grasps", type=int, default=3, help="grasps per run")
    ap.add_argument("--rate-hz", type=float, default=50.0, help="subscription rate of the clients")
    ap.add_argument("--grasp-timeout", type=float, default=60.0, help="s to wait for task_finished")
    ap.add_argument("--timeout", type=float, default=1200.0, help="hard overall limit, s")
    ap.add_argument("--record-dir", help="compare runs without and with `run --record DIR/bench.mcap`")
    args = ap.parse_args()

    def hard_timeout() -> None:
        print(json.dumps({"error": f"overall time limit of {args.timeout:.0f} s reached"}), flush=True)
        os._exit(1)  # the servers die with us (PR_SET_PDEATHSIG)

    watchdog = threading.Timer(args.timeout, hard_timeout)
    watchdog.daemon = True
    watchdog.start()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(3))
    out, code = asyncio.run(main_async(args))
    watchdog.cancel()
    print(json.dumps(out, indent=2), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
