#!/usr/bin/python3
"""Benchmark of the dvrk backend against firmware_sim's sawSocketStreamer emulation over loopback.

    tests/perf/dvrk_link_bench.py --needlepick build/bin/needlepick \
        --firmware-sim build/bin/firmware_sim --config-dir config [--grasps 2] [--runs 3]

Each run starts firmware_sim with the shipped config/dvrk/streamer-PSM1.json and
streamer-system.json (ports rewritten to free ones), then `needlepick run` with
config/system.dvrk.json pointed at them, and reports:
  * bring-up: `bringup_s` of the start-up line (bind → stream checked → power_on → home →
    ENABLED and homed) and the wall time from launch to the line;
  * grasps: N real-time grasps over POST /api/rpc (start_grasp → task_finished), outcome and time;
  * the stream: at SIGTERM, firmware_sim's servo_jp executed per second and per streamer period,
    datagrams received and sent per second;
  * staleness: firmware_sim is frozen (SIGSTOP) and /api/status is polled every 2 ms until it
    says the robot is stale; the time from SIGSTOP to that answer (an upper bound of the
    detection time: it includes the poll and the 100 Hz snapshot to the server).
Prints one JSON object on stdout (progress on stderr). A benchmark: figures never fail it.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "integration"))
import api_protocol_test as api  # noqa: E402  (ServerProcess, http helpers)
import robot_link_faults_test as links  # noqa: E402  (free ports, streamer and system configs)


def log(message: str) -> None:
    sys.stderr.write(f"[dvrk-bench] {message}\n")
    sys.stderr.flush()


def write_files(tmp: pathlib.Path, config_dir: pathlib.Path, arm_port: int,
                system_port: int) -> tuple[pathlib.Path, pathlib.Path, pathlib.Path]:
    """The shipped streamer files and config/system.dvrk.json, on free ports."""
    return (links.write_streamer_config(tmp, config_dir / "dvrk/streamer-PSM1.json", arm_port),
            links.write_streamer_config(tmp, config_dir / "dvrk/streamer-system.json", system_port),
            links.write_dvrk_config(tmp, config_dir, arm_port, system_port))


def grasp(port: int, token: str, timeout_s: float = 60.0) -> dict:
    t0 = time.monotonic()
    _, r = api.http_rpc(port, "start_grasp", None, token=token)
    if "error" in r:
        return {"outcome": "refused", "error": r["error"]}
    state = ""
    while time.monotonic() - t0 < timeout_s:
        state = api.http_status(port).get("task_state", "")
        if state in ("DONE", "ABORTED", "FAULT"):
            break
        time.sleep(0.02)
    out = {"outcome": state, "time_s": round(time.monotonic() - t0, 3)}
    _, r = api.http_rpc(port, "reset", None, token=token)  # back to IDLE, a fresh scene
    if "error" in r:
        out["reset_error"] = r["error"]
    time.sleep(1.0)  # let the fresh scene's needle settle in view
    return out


def one_run(args, tmp: pathlib.Path) -> dict:
    arm_port = links.free_udp_port()
    system_port = links.free_udp_port(arm_port)
    arm_file, system_file, config = write_files(tmp, pathlib.Path(args.config_dir).resolve(),
                                                arm_port, system_port)
    sim = subprocess.Popen([args.firmware_sim, "--streamer-config", str(arm_file),
                            "--system-streamer-config", str(system_file)],
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, preexec_fn=api._die_with_parent)
    server = api.ServerProcess(args.needlepick, extra_args=("--config", str(config)))
    result: dict = {}
    try:
        t0 = time.monotonic()
        server.start(timeout_s=90.0)
        result["startup_line_s"] = round(time.monotonic() - t0, 3)
        result["bringup_s"] = round(server.info.get("bringup_s", -1.0), 3)
        t_stream = time.monotonic()
        sent0 = api.http_status(server.port)["robot_link"]["commands_sent"]
        result["grasps"] = [grasp(server.port, server.token) for _ in range(args.grasps)]
        sent1 = api.http_status(server.port)["robot_link"]["commands_sent"]
        # servo_jp and jaw/servo_jp from bring-up to here, as needlepick handed them to its socket
        # (loopback loses none): the rate the streamer receives commands at.
        result["commands_per_s"] = round((sent1 - sent0) / (time.monotonic() - t_stream), 1)
        # Freeze the arm's process: the controller must see the stream stop.
        sim.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        stale_after = None
        while time.monotonic() - t_stop < 5.0:
            if api.http_status(server.port).get("robot_stale", False):
                stale_after = time.monotonic() - t_stop
                break
            time.sleep(0.002)
        sim.send_signal(signal.SIGCONT)
        result["stale_detected_s"] = None if stale_after is None else round(stale_after, 4)
        result["streamed_s"] = round(t_stop - t_stream, 3)
    finally:
        server.stop()
        sim.send_signal(signal.SIGCONT)
        sim.send_signal(signal.SIGTERM)
        out, _ = sim.communicate(timeout=15)
    lines = [l for l in out.decode().splitlines() if l.strip()]
    c = json.loads(lines[-1]) if lines else {}
    up = c.get("uptime_s", 0.0) or 1.0
    result["streamer"] = {
        "servo_jp_per_s": round(c.get("servo_jp_executed", 0) / up, 1),
        "servo_jp_per_period": round(c.get("servo_jp_executed", 0) / max(1, c.get("periods", 1)), 3),
        "received_per_s": round(c.get("datagrams_received", 0) / up, 1),
        "sent_per_s": round(c.get("datagrams_sent", 0) / up, 1),
        "system_commands": c.get("system_commands", 0),
        "commands_refused": c.get("commands_refused", 0),
        "state_commands_ignored": c.get("state_commands_ignored", 0),
    }
    return result


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--needlepick", required=True)
    p.add_argument("--firmware-sim", required=True)
    p.add_argument("--config-dir", required=True)
    p.add_argument("--grasps", type=int, default=2)
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            log(f"run {i + 1}/{args.runs}")
            runs.append(one_run(args, pathlib.Path(tmp)))
            log(json.dumps(runs[-1]))

    def med(key, sub=None):
        vals = [(r[sub] if sub else r).get(key) for r in runs]
        vals = [v for v in vals if isinstance(v, (int, float))]
        return round(statistics.median(vals), 4) if vals else None

    print(json.dumps({
        "runs": runs,
        "median": {
            "bringup_s": med("bringup_s"),
            "startup_line_s": med("startup_line_s"),
            "stale_detected_s": med("stale_detected_s"),
            "servo_jp_per_s": med("servo_jp_per_s", "streamer"),
            "servo_jp_per_period": med("servo_jp_per_period", "streamer"),
            "received_per_s": med("received_per_s", "streamer"),
            "commands_per_s": med("commands_per_s"),
        },
        "grasps": [g["outcome"] for r in runs for g in r.get("grasps", [])],
        "machine": {"cpus": os.cpu_count()},
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
