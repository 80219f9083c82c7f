#!/usr/bin/python3
"""Robot-link and process faults: `needlepick run` with the `dvrk` backend against the
standalone firmware_sim over loopback UDP, in sawSocketStreamer's topology: firmware_sim's arm and
system streamers (config/dvrk/streamer-*.json, their ports rewritten to free ones) send to the
ports that needlepick binds (robot_io.dvrk.arm_listen / system_listen), from ephemeral ports
where they also take commands.

    tests/integration/robot_link_faults_test.py --binary build/bin/needlepick \
        --firmware-sim build/bin/firmware_sim --config-dir config [--grasps 4] [--loss 0.2]

Checks:
  lossy_link_grasps  firmware_sim drops, duplicates and reorders 20 % of the datagrams in both
                     directions (state stream and commands). `run` still brings the arm up (its
                     enable and home are repeated until the arm answers), and every real-time
                     grasp ends either grasped or held safely (ABORTED, the arm ENABLED and fresh,
                     never FAULT). One grasp also gets a link outage (firmware_sim frozen for
                     0.4 s): the controller must see the robot stale (status robot_stale, the
                     link counters, a robot_stale event) and hold. The link counters must show
                     the duplicates and reordered items were seen and ignored.
  bringup_over_lossy_commands
                     70 % of the commands lost: `run` still enables and homes the arm, 3 times.
  kill9_mid_grasp    `needlepick` is SIGKILLed mid-grasp; the arm (firmware_sim outlives it) must
                     hold its last setpoint: a probe of our own binds the port needlepick had
                     (free once it is dead) and reads firmware_sim's stream for a few seconds (its setpoint must not change at all, its joints must stay
                     within encoder noise once settled). A restarted `needlepick` must come up
                     with the task IDLE, report the arm's real state and joints, and never move
                     it or resume the grasp on its own (status polled for a few seconds).
  restart_on_faulted_arm
                     the arm faults while no controller runs (the probe, in needlepick's place,
                     sends it a servo_jp jump); a started `needlepick` reports the
                     FAULT and leaves it (no enable, no homing, no motion; start_grasp refused).

Nothing here asserts how fast anything is (the machines are small and shared): timeouts are
backstops only. Figures (grasp outcomes, staleness, drift in rad/m, restart-to-ready time) are
printed, and the last stdout line is one JSON object with them. Exit 0 when every check passed,
1 when one failed, 2 on the overall time limit. Every child process is stopped at the end
(SIGTERM, then SIGKILL) and dies with this script (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from typing import Optional

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import api_protocol_test as api  # noqa: E402  (ServerProcess, RpcClient, http_status, ...)

CheckFailed = api.CheckFailed
expect = api.expect
note = api.note

DEFAULT_LOSS = 0.2  # 20 % in each direction, the rate the tests are specified for
# Once settled, a holding arm moves only by encoder noise (config/firmware_sim.json: position
# noise ≤ 2e-5, resolution ≤ 5e-5): a drift beyond these is motion.
HOLD_TOLERANCE = [5e-4, 5e-4, 5e-5, 5e-4, 5e-4, 5e-4]  # rad, rad, m, rad, rad, rad
JAW_HOLD_TOLERANCE_RAD = 5e-4
MOVING_STATES = {"FOLLOWING", "APPROACHING", "GRASPING", "RETURNING"}


def free_udp_port(*taken: int) -> int:
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in taken:
            return port


def read_streamer_config(path: pathlib.Path) -> dict:
    """A sawSocketStreamer configuration file: JSON with C comments (as upstream's)."""
    text = path.read_text()
    out, i, in_string = [], 0, False
    while i < len(text):
        c = text[i]
        if in_string:
            out.append(c)
            if c == "\\":
                out.append(text[i + 1])
                i += 1
            elif c == '"':
                in_string = False
        elif c == '"':
            in_string = True
            out.append(c)
        elif text.startswith("/*", i):
            i = text.index("*/", i + 2) + 1
        elif text.startswith("//", i):
            i = text.find("\n", i)
            if i < 0:
                break
            out.append("\n")
        else:
            out.append(c)
        i += 1
    return json.loads("".join(out))


def write_streamer_config(directory: pathlib.Path, source: pathlib.Path, port: int) -> pathlib.Path:
    """A copy of a streamer configuration that sends to 127.0.0.1:port (which needlepick binds)."""
    cfg = read_streamer_config(source)
    cfg["ip"] = "127.0.0.1"
    cfg["port"] = str(port)  # upstream writes the port as a string
    path = directory / f"{source.stem}.{port}.json"
    path.write_text(json.dumps(cfg, indent=2))
    return path


def write_dvrk_config(directory: pathlib.Path, config_dir: pathlib.Path, arm_port: int,
                      system_port: int) -> pathlib.Path:
    """config/system.dvrk.json with absolute paths, listening where firmware_sim's streamers send."""
    cfg = json.loads((config_dir / "system.dvrk.json").read_text())
    cfg["robot"]["kinematics"] = str(config_dir / cfg["robot"]["kinematics"])
    for key in ("stereo", "X_EW", "X_RW"):
        cfg["calibration"][key] = str(config_dir / cfg["calibration"][key])
    cfg["robot_io"]["dvrk"]["arm_listen"] = f"127.0.0.1:{arm_port}"
    cfg["robot_io"]["dvrk"]["system_listen"] = f"127.0.0.1:{system_port}"
    cfg["robot_io"]["dvrk"]["streamer_host"] = "127.0.0.1"
    cfg["robot_io"]["bringup_timeout_s"] = 60.0  # a backstop on a loaded machine
    path = directory / f"system.dvrk.{arm_port}.json"
    path.write_text(json.dumps(cfg, indent=2))
    return path


class FirmwareSim:
    """The standalone simulated dVRK; its arm and system streamers send to 127.0.0.1:arm_port and
    127.0.0.1:system_port (config/dvrk/streamer-*.json with those ports), which the client binds.
    """

    def __init__(self, binary: str, tmp: pathlib.Path, config_dir: pathlib.Path,
                 extra_args: list[str]):
        self.arm_port = free_udp_port()
        self.system_port = free_udp_port(self.arm_port)
        dvrk = config_dir / "dvrk"
        self.arm_config = write_streamer_config(tmp, dvrk / "streamer-PSM1.json", self.arm_port)
        self.system_config = write_streamer_config(tmp, dvrk / "streamer-system.json",
                                                   self.system_port)
        self.cmd = [binary, "--streamer-config", str(self.arm_config),
                    "--system-streamer-config", str(self.system_config)] + extra_args
        self._stderr = tempfile.TemporaryFile(mode="w+b")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=self._stderr, preexec_fn=api._die_with_parent)
        self.summary: dict = {}

    def dvrk_config(self, tmp: pathlib.Path, config_dir: pathlib.Path) -> pathlib.Path:
        """needlepick's system config for this simulator."""
        return write_dvrk_config(tmp, config_dir, self.arm_port, self.system_port)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def freeze(self, seconds: float) -> None:
        """A link outage: the process stops sending and receiving (SIGSTOP … SIGCONT)."""
        self.proc.send_signal(signal.SIGSTOP)
        try:
            time.sleep(seconds)
        finally:
            self.proc.send_signal(signal.SIGCONT)

    def stop(self) -> Optional[int]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        out = self.proc.stdout.read().decode("utf-8", "replace") if self.proc.stdout else ""
        lines = [l for l in out.splitlines() if l.strip()]
        if lines:
            try:
                self.summary = json.loads(lines[-1])
            except json.JSONDecodeError:
                pass
        return self.proc.returncode

    def kill_now(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGCONT)
                self.proc.kill()
            except OSError:
                pass

    def stderr_tail(self, lines: int = 20) -> str:
        self._stderr.flush()
        self._stderr.seek(0)
        return "\n".join(self._stderr.read().decode("utf-8", "replace").splitlines()[-lines:])


class ArmProbe:
    """Reads firmware_sim's arm stream directly, in needlepick's place.

    The arm streamer sends to its configured port (the one needlepick binds), or to whoever sent
    it a datagram last — needlepick, from that same port. With needlepick dead nobody holds the
    port, so the probe binds it and receives the stream without sending anything. Commands
    (send) go to the streamer's source port, learnt from the stream. Collects measured_js,
    setpoint_js, jaw/measured_js and operating_state, keyed by the arm's own timestamps."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))  # free: needlepick, which bound it, is dead
        self.sock.settimeout(0.2)
        self.streamer: Optional[tuple[str, int]] = None  # its source address, from the stream
        self.items: dict[str, list[tuple[float, list[float]]]] = {
            "measured_js": [], "setpoint_js": [], "jaw/measured_js": []}
        self.operating_states: list[dict] = []
        self.datagrams = 0

    def collect(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data, sender = self.sock.recvfrom(4096)
            except socket.timeout:
                continue
            if sender[0] != "127.0.0.1":
                continue
            if self.streamer is not None and sender != self.streamer:
                continue  # only the arm streamer sends here
            self.streamer = sender
            self.datagrams += 1
            msg = json.loads(data)  # one item per datagram, ending with a newline
            key, value = next(iter(msg.items()))
            if key in self.items:
                self.items[key].append((float(value["Timestamp"]), [float(v) for v in value["Position"]]))
            elif key == "operating_state":
                self.operating_states.append(value)
        for series in self.items.values():
            series.sort(key=lambda s: s[0])

    def send(self, item: dict) -> None:
        if self.streamer is None:
            raise CheckFailed("the probe has not heard the arm streamer: nowhere to send")
        self.sock.sendto(json.dumps(item).encode(), self.streamer)

    def clear(self) -> None:
        for series in self.items.values():
            series.clear()
        self.operating_states.clear()

    def close(self) -> None:
        self.sock.close()


def spread(samples: list[list[float]]) -> list[float]:
    """Per joint, max − min."""
    return [max(s[i] for s in samples) - min(s[i] for s in samples) for i in range(len(samples[0]))]


def max_abs_diff(a: list[float], b: list[float]) -> list[float]:
    return [abs(x - y) for x, y in zip(a, b)]


def within(values: list[float], tolerance: list[float]) -> bool:
    return all(v <= t for v, t in zip(values, tolerance))


def fmt(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.2e}" for v in values) + "]"


class Runner:
    def __init__(self) -> None:
        self.results: list[dict] = []
        self.figures: dict = {}

    async def check(self, name: str, coro) -> None:
        print(f"[ RUN  ] {name}", flush=True)
        t0 = time.monotonic()
        try:
            await coro
            ok, why = True, ""
        except CheckFailed as e:
            ok, why = False, str(e)
        except Exception as e:  # a bug or an environment problem: a failure, with its trace
            ok, why = False, f"{type(e).__name__}: {e}\n{traceback.format_exc()}"
        dt = time.monotonic() - t0
        print(f"[{'  OK  ' if ok else ' FAIL '}] {name} ({dt:.1f} s){'' if ok else ': ' + why}",
              flush=True)
        self.results.append({"name": name, "ok": ok})

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.results if not r["ok"]]


class Children:
    """Every child started, so that the hard timeout and the end stop them all."""

    def __init__(self) -> None:
        self.items: list = []

    def add(self, child):
        self.items.append(child)
        return child

    def kill_all(self) -> None:
        for c in self.items:
            c.kill_now()


async def start_server(args, children: Children, config: pathlib.Path) -> tuple[api.ServerProcess, float]:
    server = children.add(api.ServerProcess(args.binary, extra_args=("--config", str(config))))
    t0 = time.monotonic()
    await asyncio.to_thread(server.start, 90.0)
    return server, time.monotonic() - t0


async def grasp_once(client: api.RpcClient, server: api.ServerProcess, sim: FirmwareSim,
                     outage_s: float) -> dict:
    """One grasp; with outage_s > 0 firmware_sim is frozen that long once the arm follows."""
    since = len(client.events)
    status = await asyncio.to_thread(api.http_status, server.port)
    stale_before = status["robot_link"]["stale_transitions"]
    t0 = time.monotonic()
    api.expect_result(await client.call("start_grasp"), "start_grasp")
    seen_stale = False
    if outage_s > 0:
        await api.wait_task_state(server.port, MOVING_STATES, 60)
        freezer = asyncio.create_task(asyncio.to_thread(sim.freeze, outage_s))
        while not freezer.done():  # sample the status while the link is down
            st = await asyncio.to_thread(api.http_status, server.port)
            seen_stale = seen_stale or bool(st.get("robot_stale"))
            await asyncio.sleep(0.02)
        await freezer
    _, fin = await client.wait_event(lambda e: e.get("type") == "task_finished", 120, since)
    elapsed = time.monotonic() - t0
    status = await asyncio.to_thread(api.http_status, server.port)
    events = [e for _, e in client.events[since:]]
    return {
        "outcome": fin.get("outcome"),
        "state": fin.get("state"),
        "reason": fin.get("reason"),
        "wall_s": round(elapsed, 2),
        "outage_s": outage_s,
        "stale_seen_in_status": seen_stale,
        "stale_transitions": status["robot_link"]["stale_transitions"] - stale_before,
        "robot_stale_events": sum(1 for e in events if e.get("type") == "log"
                                  and str(e.get("message", "")).startswith("robot_stale")),
        "operating_state_after": status["operating_state"],
        "robot_stale_after": status["robot_stale"],
    }


async def lossy_link_grasps(args, children: Children, figures: dict, tmp: pathlib.Path) -> None:
    loss = args.loss
    faults = [f"{loss}"] * 6
    sim = children.add(FirmwareSim(args.firmware_sim, tmp, args.config_dir, [
        "--seed", "8", "--drop", faults[0], "--duplicate", faults[1], "--reorder", faults[2],
        "--command-drop", faults[3], "--command-duplicate", faults[4], "--command-reorder", faults[5]]))
    config = sim.dvrk_config(tmp, args.config_dir)
    server, ready_s = await start_server(args, children, config)
    note(f"run up with the dvrk backend over a {loss:.0%} lossy link in {ready_s:.1f} s (bring-up "
         f"{server.info.get('bringup_s', float('nan')):.2f} s, "
         f"{server.info.get('bringup_retries')} repeated commands)")
    client = await api.RpcClient.connect(server.ws_url, "lossy")
    trials = []
    try:
        await client.authenticate(server.token)
        for i in range(args.grasps):
            outage = 0.4 if i == 1 else 0.0
            t = await grasp_once(client, server, sim, outage)
            trials.append(t)
            note(f"grasp {i + 1}/{args.grasps}: {t['outcome']} ({t['state']}, {t['reason']}) in "
                 f"{t['wall_s']} s; outage {outage} s; stale transitions {t['stale_transitions']}, "
                 f"robot_stale events {t['robot_stale_events']}, stale seen in status "
                 f"{t['stale_seen_in_status']}; arm after: {t['operating_state_after']['state']}")
            op = t["operating_state_after"]
            expect(t["outcome"] in ("grasped", "missed", "aborted"),
                   f"grasp {i + 1} ended {t['outcome']} ({t['state']}, {t['reason']}): not grasped "
                   f"and not a safe hold; arm {op}; firmware_sim: {sim.stderr_tail(5)}")
            expect(op["state"] == "ENABLED" and op["is_homed"] and not t["robot_stale_after"],
                   f"grasp {i + 1}: the arm is not ENABLED, homed and fresh afterwards: {op}")
            if outage > 0:
                expect(t["stale_transitions"] >= 1,
                       f"grasp {i + 1}: a {outage} s outage gave no stale transition")
            r = await client.call("reset")
            api.expect_result(r, f"reset after grasp {i + 1}")
            await api.wait_task_state(server.port, "IDLE", 30)
        status = await asyncio.to_thread(api.http_status, server.port)
        link = status["robot_link"]
    finally:
        await client.close()
        rc = await asyncio.to_thread(server.stop)
        await asyncio.to_thread(sim.stop)
    s = sim.summary
    grasped = sum(1 for t in trials if t["outcome"] == "grasped")
    figures["lossy_link"] = {
        "loss": {"drop": loss, "duplicate": loss, "reorder": loss, "both_directions": True},
        "grasps": len(trials), "grasped": grasped, "held": len(trials) - grasped,
        "trials": trials, "controller_link_counters": link, "run_ready_s": round(ready_s, 2),
        "bringup_s": server.info.get("bringup_s"),
        "firmware_sim": {k: s.get(k) for k in (
            "injected_drops", "injected_duplicates", "injected_reorders", "injected_command_drops",
            "injected_command_duplicates", "injected_command_reorders", "commands_applied",
            "commands_refused", "datagrams_rejected")},
    }
    note(f"{grasped}/{len(trials)} grasped, {len(trials) - grasped} held; controller link "
         f"counters {link}; firmware_sim injected {figures['lossy_link']['firmware_sim']}")
    expect(rc == 0, f"needlepick exit code on SIGTERM: {rc}")
    expect(link["messages_rejected"] == 0, f"valid datagrams were rejected: {link}")
    if loss > 0:  # the faults did happen, in both directions, and were ignored
        expect(link["duplicates"] > 0 and link["out_of_order"] > 0,
               f"the controller saw no duplicated or reordered items: {link}")
        expect(s.get("injected_command_drops", 0) > 0 and s.get("injected_command_reorders", 0) > 0
               and s.get("injected_command_duplicates", 0) > 0,
               f"no command-direction faults were injected: {s}")
    expect(any(t["stale_seen_in_status"] or t["stale_transitions"] for t in trials),
           "the outage was never seen as a stale robot")


async def bringup_over_lossy_commands(args, children: Children, figures: dict,
                                      tmp: pathlib.Path) -> None:
    """`run` enables and homes the arm although 70 % of its commands are lost: the enable and
    the home are repeated until the arm answers (with one attempt each, a start succeeds with
    probability 0.3 · 0.3 = 9 %; and none of 3 starts needs a repeat with probability < 0.1 %)."""
    starts = []
    for attempt in range(3):
        sim = children.add(FirmwareSim(args.firmware_sim, tmp, args.config_dir, [
            "--seed", str(5 + attempt), "--command-drop", "0.7", "--drop", "0.2"]))
        config = sim.dvrk_config(tmp, args.config_dir)
        try:
            server, ready_s = await start_server(args, children, config)
        except api.ServerError as e:
            sim.stop()
            raise CheckFailed(f"start {attempt + 1}: run did not come up over the lossy link: {e}")
        status = await asyncio.to_thread(api.http_status, server.port)
        rc = await asyncio.to_thread(server.stop)
        await asyncio.to_thread(sim.stop)
        op = status["operating_state"]
        retries = server.info.get("bringup_retries")
        starts.append({"ready_s": round(ready_s, 2), "bringup_s": server.info.get("bringup_s"),
                       "bringup_retries": retries,
                       "command_drops": sim.summary.get("injected_command_drops")})
        note(f"start {attempt + 1}: ready after {ready_s:.2f} s (bring-up "
             f"{server.info.get('bringup_s', float('nan')):.2f} s), arm {op['state']} homed "
             f"{op['is_homed']}; enable/home repeated {retries} times; firmware_sim dropped "
             f"{sim.summary.get('injected_command_drops')} commands")
        expect(op["state"] == "ENABLED" and op["is_homed"], f"start {attempt + 1}: arm {op}")
        expect(rc == 0, f"start {attempt + 1}: exit code on SIGTERM {rc}")
    figures["bringup_70pct_commands_lost"] = starts
    # The seeds are chosen so that enable or home is lost; if none was, this proved nothing.
    expect(sum(s["bringup_retries"] or 0 for s in starts) > 0,
           f"no enable or home was lost in {len(starts)} starts: the check proves nothing")


async def kill9_mid_grasp(args, children: Children, figures: dict, tmp: pathlib.Path) -> None:
    sim = children.add(FirmwareSim(args.firmware_sim, tmp, args.config_dir, ["--seed", "3"]))
    config = sim.dvrk_config(tmp, args.config_dir)
    server, _ = await start_server(args, children, config)
    client = await api.RpcClient.connect(server.ws_url, "kill9")
    try:
        await client.authenticate(server.token)
        api.expect_result(await client.call("start_grasp"), "start_grasp")
        st = await api.wait_task_state(server.port, {"APPROACHING", "GRASPING"}, 90)
    finally:
        await client.close()
    killed_in = st["task_state"]
    server.proc.kill()  # SIGKILL: no hold, no goodbye
    await asyncio.to_thread(server.proc.wait, 10)
    t_kill = time.monotonic()
    expect(sim.alive(), "firmware_sim died with the controller")

    probe = ArmProbe(sim.arm_port)
    try:
        await asyncio.to_thread(probe.collect, args.observe_s)
    finally:
        probe.close()
    measured = probe.items["measured_js"]
    setpoints = probe.items["setpoint_js"]
    jaw = probe.items["jaw/measured_js"]
    expect(len(measured) > 20 and len(setpoints) > 20,
           f"the probe got too little of firmware_sim's stream: {len(measured)} measured_js")
    states = {(o["State"], o["IsHomed"]) for o in probe.operating_states}
    expect(len(probe.operating_states) > 0, "no operating_state from firmware_sim")
    arm_state = probe.operating_states[-1]
    expect(len(states) == 1, f"the operating state changed after the kill: {probe.operating_states}")
    # The setpoint is the last one the controller sent: it must not change at all.
    sp_spread = spread([p for _, p in setpoints])
    # Joints: once settled on that setpoint (the first second: the arm was moving when killed),
    # only encoder noise.
    t_first = measured[0][0]
    settled = [p for t, p in measured if t >= t_first + 1.0]
    expect(len(settled) > 10, "the observation window is too short to see the arm settled")
    drift = spread(settled)
    jaw_settled = [p[0] for t, p in jaw if t >= t_first + 1.0]
    jaw_drift = max(jaw_settled) - min(jaw_settled) if jaw_settled else 0.0
    settle_motion = max_abs_diff(measured[0][1], measured[-1][1])
    to_setpoint = max_abs_diff(measured[-1][1], setpoints[-1][1])
    last_measured = measured[-1][1]
    note(f"killed in {killed_in}; firmware_sim's arm afterwards: {arm_state['State']}, homed "
         f"{arm_state['IsHomed']} ({arm_state.get('SubState', '')!r})")
    note(f"over {measured[-1][0] - t_first:.1f} s of stream: setpoint spread {fmt(sp_spread)}; "
         f"settled joint drift {fmt(drift)} (rad, rad, m, rad, rad, rad); jaw drift "
         f"{jaw_drift:.2e} rad; motion while settling {fmt(settle_motion)}; |measured − setpoint| "
         f"at the end {fmt(to_setpoint)}")
    expect(max(sp_spread) == 0.0, f"the arm's setpoint changed after the kill: {fmt(sp_spread)}")
    expect(within(drift, HOLD_TOLERANCE), f"the arm drifted after the kill: {fmt(drift)}")
    expect(jaw_drift <= JAW_HOLD_TOLERANCE_RAD, f"the jaw drifted after the kill: {jaw_drift:.2e}")

    # Restart: IDLE, the arm's real state, no motion, no grasp resumed.
    t_restart = time.monotonic()
    server2, ready_s = await start_server(args, children, config)
    restart_after_kill_s = t_restart - t_kill
    status = await asyncio.to_thread(api.http_status, server2.port)
    note(f"restarted {restart_after_kill_s:.1f} s after the kill; ready (start-up line) after "
         f"{ready_s:.2f} s: task {status['task_state']}, arm {status['operating_state']}")
    expect(status["task_state"] == "IDLE", f"restarted task state {status['task_state']}")
    expect(status["operating_state"]["state"] == arm_state["State"]
           and status["operating_state"]["is_homed"] == arm_state["IsHomed"],
           f"restarted status reports {status['operating_state']}, the arm is {arm_state}")
    expect(not status["robot_stale"], "restarted controller reports the robot stale")
    first = status["measured_js"]["position"]
    restart_offset = max_abs_diff(first, last_measured)
    expect(within(restart_offset, HOLD_TOLERANCE),
           f"restarted status joints differ from the arm's: {fmt(restart_offset)}")
    worst = [0.0] * 6
    states_seen = set()
    deadline = time.monotonic() + args.observe_s
    polls = 0
    while time.monotonic() < deadline:
        st = await asyncio.to_thread(api.http_status, server2.port)
        polls += 1
        states_seen.add(st["task_state"])
        worst = [max(w, d) for w, d in zip(worst, max_abs_diff(st["measured_js"]["position"], last_measured))]
        await asyncio.sleep(0.1)
    note(f"{polls} status polls over {args.observe_s:.0f} s after the restart: task states "
         f"{sorted(states_seen)}; largest joint offset from the held position {fmt(worst)}")
    rc = await asyncio.to_thread(server2.stop)
    await asyncio.to_thread(sim.stop)
    figures["kill9"] = {
        "killed_in": killed_in,
        "arm_after_kill": arm_state,
        "observed_s": round(measured[-1][0] - t_first, 2),
        "setpoint_spread": sp_spread,
        "settled_drift": drift, "settled_drift_max": max(drift), "jaw_drift_rad": jaw_drift,
        "motion_while_settling": settle_motion,
        "restart_to_ready_s": round(ready_s, 2),
        "restarted_task_states": sorted(states_seen),
        "restarted_max_joint_offset": worst,
    }
    expect(states_seen == {"IDLE"}, f"the restarted controller left IDLE: {sorted(states_seen)}")
    expect(within(worst, HOLD_TOLERANCE), f"the arm moved after the restart: {fmt(worst)}")
    expect(rc == 0, f"restarted needlepick exit code on SIGTERM: {rc}")


async def restart_on_faulted_arm(args, children: Children, figures: dict,
                                 tmp: pathlib.Path) -> None:
    """The arm faults while no controller runs (here: a probe's servo_jp jump trips the
    tracking-error limit). A (re)started `needlepick` must report the FAULT and leave it: no
    enable, no homing, no motion, the task IDLE and start_grasp refused."""
    sim = children.add(FirmwareSim(args.firmware_sim, tmp, args.config_dir, ["--seed", "4"]))
    config = sim.dvrk_config(tmp, args.config_dir)
    server, _ = await start_server(args, children, config)
    server.proc.kill()
    await asyncio.to_thread(server.proc.wait, 10)
    probe = ArmProbe(sim.arm_port)
    try:
        await asyncio.to_thread(probe.collect, 0.5)
        expect(len(probe.items["measured_js"]) > 0, "no measured_js from firmware_sim")
        q = probe.items["measured_js"][-1][1]
        goal = [q[0] + 1.0] + q[1:]  # twice the yaw tracking tolerance in one step
        probe.send({"servo_jp": {"Goal": goal}})
        await asyncio.to_thread(probe.collect, 1.5)
        expect(probe.operating_states and probe.operating_states[-1]["State"] == "FAULT",
               f"the arm did not fault: {probe.operating_states[-1:]}")
        probe.clear()
        await asyncio.to_thread(probe.collect, 1.0)  # the faulted arm, at rest
    finally:
        probe.close()
    arm_state = probe.operating_states[-1]
    held = probe.items["measured_js"][-1][1]
    note(f"arm faulted with no controller: {arm_state['State']} ({arm_state.get('SubState')!r})")
    server2, ready_s = await start_server(args, children, config)
    warnings = server2.info.get("warnings", [])
    note(f"restarted: ready after {ready_s:.2f} s; warnings {warnings}")
    client = await api.RpcClient.connect(server2.ws_url, "faulted")
    try:
        await client.authenticate(server2.token)
        worst = [0.0] * 6
        seen_states: set = set()
        seen_arm: set = set()
        deadline = time.monotonic() + args.observe_s
        while time.monotonic() < deadline:
            st = await asyncio.to_thread(api.http_status, server2.port)
            seen_states.add(st["task_state"])
            seen_arm.add(st["operating_state"]["state"])
            worst = [max(w, d) for w, d in zip(worst, max_abs_diff(st["measured_js"]["position"], held))]
            await asyncio.sleep(0.1)
        refused = await client.call("start_grasp")
    finally:
        await client.close()
    rc = await asyncio.to_thread(server2.stop)
    await asyncio.to_thread(sim.stop)
    note(f"over {args.observe_s:.0f} s: task states {sorted(seen_states)}, arm states "
         f"{sorted(seen_arm)}, largest joint offset {fmt(worst)}; start_grasp -> "
         f"{refused.get('error', refused.get('result'))}")
    figures["restart_on_faulted_arm"] = {
        "arm": arm_state, "restart_to_ready_s": round(ready_s, 2), "warnings": warnings,
        "task_states": sorted(seen_states), "arm_states": sorted(seen_arm),
        "max_joint_offset": worst}
    expect(any("FAULT" in w for w in warnings), f"the start-up line does not report the FAULT: {warnings}")
    expect(seen_arm == {"FAULT"}, f"the restarted controller changed the arm's state: {sorted(seen_arm)}")
    expect(seen_states == {"IDLE"}, f"the task left IDLE: {sorted(seen_states)}")
    expect(within(worst, HOLD_TOLERANCE), f"the faulted arm moved after the restart: {fmt(worst)}")
    api.expect_error(refused, api.REFUSED_FOR_SAFETY, "start_grasp on a faulted arm")
    expect(rc == 0, f"exit code on SIGTERM: {rc}")


async def run_all(args, runner: Runner, children: Children, tmp: pathlib.Path) -> None:
    if "lossy_link_grasps" in args.checks:
        await runner.check("lossy_link_grasps", lossy_link_grasps(args, children, runner.figures, tmp))
    if "bringup_over_lossy_commands" in args.checks:
        await runner.check("bringup_over_lossy_commands",
                           bringup_over_lossy_commands(args, children, runner.figures, tmp))
    if "kill9_mid_grasp" in args.checks:
        await runner.check("kill9_mid_grasp", kill9_mid_grasp(args, children, runner.figures, tmp))
    if "restart_on_faulted_arm" in args.checks:
        await runner.check("restart_on_faulted_arm",
                           restart_on_faulted_arm(args, children, runner.figures, tmp))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", required=True, help="path to needlepick")
    ap.add_argument("--firmware-sim", required=True, help="path to firmware_sim")
    ap.add_argument("--config-dir", required=True, help="the shipped config/ directory")
    ap.add_argument("--grasps", type=int, default=4, help="grasps over the lossy link")
    ap.add_argument("--loss", type=float, default=DEFAULT_LOSS,
                    help="drop, duplicate and reorder probability, each direction (0: a baseline)")
    ap.add_argument("--observe-s", type=float, default=4.0, help="observation after kill/restart, s")
    ap.add_argument("--checks", default="lossy_link_grasps,bringup_over_lossy_commands,"
                    "kill9_mid_grasp,restart_on_faulted_arm")
    ap.add_argument("--timeout", type=float, default=540.0, help="hard overall limit, s")
    args = ap.parse_args()
    args.binary = os.path.abspath(args.binary)
    args.firmware_sim = os.path.abspath(args.firmware_sim)
    args.config_dir = pathlib.Path(args.config_dir).resolve()
    args.checks = set(args.checks.split(","))

    children = Children()
    runner = Runner()

    def hard_timeout() -> None:
        print(f"FAIL: overall time limit of {args.timeout:.0f} s reached; killing the children",
              flush=True)
        children.kill_all()
        os._exit(2)

    watchdog = threading.Timer(args.timeout, hard_timeout)
    watchdog.daemon = True
    watchdog.start()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(3))
    try:
        with tempfile.TemporaryDirectory(prefix="needlepick_link_test_") as tmp:
            asyncio.run(run_all(args, runner, children, pathlib.Path(tmp)))
    finally:
        for c in children.items:  # normally already stopped
            if c.alive():
                c.kill_now()
        watchdog.cancel()
    print(json.dumps({"checks": {r["name"]: r["ok"] for r in runner.results},
                      "failed": [r["name"] for r in runner.failed], "figures": runner.figures}),
          flush=True)
    return 1 if runner.failed or not runner.results else 0


if __name__ == "__main__":
    sys.exit(main())
