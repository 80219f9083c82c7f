#!/usr/bin/python3
"""`needlepick run` refuses corrupt, missing or mismatched configuration and calibration files
: it exits non-zero before anything moves, with `{"error":{"code":"config",...}}` whose
`file` is the file at fault and `field` the JSON pointer (or the calibration key) at fault, and
whose message names both.

    tests/integration/run_config_test.py --binary build/bin/needlepick --config-dir config

Every file `run` loads is covered: the system configuration, the robot kinematics, the simulated
arm (firmware_sim.json), vision, task, the simulated scene and endoscope (--scene, --camera), the
endoscope's camera model and the three calibration files; each as truncated JSON/YAML, a wrong
type, an out-of-range number, a missing file, plus an unknown backend and image-size mismatches
(calibration vs stereo file, camera vs calibration). Each case runs `run --check` (which loads
every file through the same code as `run`); a few also run the real `run`, which must refuse in
the same way without ever serving. The shipped configuration is copied to a temporary directory
and only the copy is damaged. Prints one line per case and a JSON summary; exit 0 when every case
held, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
from typing import Callable, Optional

Mutator = Callable[[pathlib.Path], None]


def load(p: pathlib.Path) -> dict:
    return json.loads(p.read_text())


def save(p: pathlib.Path, doc: dict) -> None:
    p.write_text(json.dumps(doc, indent=2))


def truncate(p: pathlib.Path) -> None:
    text = p.read_text()
    p.write_text(text[: len(text) // 2])


def set_json(rel: str, pointer: list, value) -> Mutator:
    def mutate(root: pathlib.Path) -> None:
        doc = load(root / rel)
        node = doc
        for key in pointer[:-1]:
            node = node[key]
        node[pointer[-1]] = value
        save(root / rel, doc)
    return mutate


def truncated(rel: str) -> Mutator:
    return lambda root: truncate(root / rel)


def removed(rel: str) -> Mutator:
    return lambda root: (root / rel).unlink()


def written(rel: str, text: str) -> Mutator:
    return lambda root: (root / rel).write_text(text)


def replace_text(rel: str, old: str, new: str) -> Mutator:
    def mutate(root: pathlib.Path) -> None:
        text = (root / rel).read_text()
        assert old in text, f"{rel} has no {old!r}"
        (root / rel).write_text(text.replace(old, new, 1))
    return mutate


def png(width: int, height: int, grey: int) -> bytes:
    """A solid grey 8-bit RGB PNG (zlib and struct only: no imaging library on these machines)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    raw = b"".join(b"\x00" + bytes([grey]) * (3 * width) for _ in range(height))
    return (b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def images(width: int, height: int) -> Mutator:
    """Two eyes of three images each under rec/, and the system file's camera set to them."""
    def mutate(root: pathlib.Path) -> None:
        for eye in ("left", "right"):
            (root / "rec" / eye).mkdir(parents=True)
            for k in range(3):
                (root / "rec" / eye / f"{k:04d}.png").write_bytes(png(width, height, 40 + k))
        set_json(SYSTEM, ["camera"], {"source": "images", "left": "rec/left/*.png",
                                      "right": "rec/right/*.png"})(root)
    return mutate


def video(width: int, height: int) -> Mutator:
    """Three pairs of the simulated endoscope at width x height written by `needlepick render`
    under rec/, and the system file's camera set to the two files."""
    def mutate(root: pathlib.Path) -> None:
        p = subprocess.run([BINARY[0], "render", "--out", str(root / "rec"), "--frames", "3",
                            "--resolution", f"{width}x{height}"], stdin=subprocess.DEVNULL,
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, f"render failed: {p.stdout} {p.stderr[-400:]}"
        set_json(SYSTEM, ["camera"], {"source": "video", "left": "rec/left.avi",
                                      "right": "rec/right.avi"})(root)
    return mutate


BINARY: list[str] = []  # set by main(): the mutators above that run needlepick need it

def mcap(messages: dict) -> bytes:
    """An MCAP file (https://mcap.dev/spec) of JSON channels, {topic: [payload, ...]}: the
    messages outside chunks, no summary; each topic's n-th message logged at n * 0.2 s."""
    import struct

    def record(op: int, content: bytes) -> bytes:
        return struct.pack("<BQ", op, len(content)) + content

    def string(s: str) -> bytes:
        return struct.pack("<I", len(s.encode())) + s.encode()
    magic = b"\x89MCAP0\r\n"
    out = magic + record(0x01, string("") + string("run_config_test.py"))
    out += record(0x03, struct.pack("<H", 1) + string("foxglove.CompressedImage")
                  + string("jsonschema") + string("{}"))
    for channel_id, (topic, payloads) in enumerate(messages.items()):
        out += record(0x04, struct.pack("<HH", channel_id, 1) + string(topic) + string("json")
                      + struct.pack("<I", 0))
        for k, payload in enumerate(payloads):
            t = 1_700_000_000_000_000_000 + k * 200_000_000
            out += record(0x05, struct.pack("<HIQQ", channel_id, k, t, t) + payload.encode())
    out += record(0x0F, struct.pack("<I", 0))
    return out + record(0x02, struct.pack("<QQI", 0, 0, 0)) + magic


def recording(width: int, height: int, topics=("/camera/left/image", "/camera/right/image")
              ) -> Mutator:
    """rec.mcap of three frames of CompressedImage PNGs on `topics`, and the camera set to it."""
    import base64

    def mutate(root: pathlib.Path) -> None:
        image = json.dumps({"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "E", "format": "png",
                            "data": base64.b64encode(png(width, height, 60)).decode()})
        (root / "rec.mcap").write_bytes(mcap({t: [image] * 3 for t in topics}))
        set_json(SYSTEM, ["camera"], {"source": "mcap", "file": "rec.mcap",
                                      "with_sim_robot": True})(root)
    return mutate


_HELD_SOCKETS = []


def dvrk_port_taken(root: pathlib.Path) -> None:
    """The dvrk backend told to bind a UDP port this test holds: configure fails."""
    import socket
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    _HELD_SOCKETS.append(sock)
    set_json(SYSTEM, ["robot_io"], {"backend": "dvrk", "dvrk": {
        "arm_listen": f"127.0.0.1:{sock.getsockname()[1]}"}})(root)


class Case:
    def __init__(self, name: str, mutate: Mutator, file: str, field: Optional[str],
                 also_run: bool = False, args: tuple = (), code: str = "config",
                 message_has: tuple = (), run_only: bool = False):
        self.name = name
        self.run_only = run_only    # only the real `run` (what --check does not start)
        self.code = code            # the error object's code
        self.message_has = message_has  # for code "camera": what the message must name
        self.mutate = mutate
        self.file = file            # relative to the copied config directory
        self.field = field          # expected JSON pointer / key; None: not checked ("" = whole file)
        self.also_run = also_run    # also start the real `run`
        self.args = args


SYSTEM = "system.sim.json"
CASES = [
    # The system configuration.
    Case("system: truncated JSON", truncated(SYSTEM), SYSTEM, "", also_run=True),
    Case("system: wrong type", set_json(SYSTEM, ["robot_io", "bringup_timeout_s"], "ten"),
         SYSTEM, "/robot_io/bringup_timeout_s"),
    Case("system: out-of-range number",
         set_json(SYSTEM, ["robot_io", "dvrk"], {"servo_rate_hz": 70000}),
         SYSTEM, "/robot_io/dvrk/servo_rate_hz"),
    Case("system: dvrk listen address without a port",
         set_json(SYSTEM, ["robot_io", "dvrk"], {"arm_listen": "127.0.0.1"}),
         SYSTEM, "/robot_io/dvrk/arm_listen"),
    Case("system: unknown backend", set_json(SYSTEM, ["robot_io", "backend"], "ros2"),
         SYSTEM, "/robot_io/backend", also_run=True),
    Case("system: unknown field", set_json(SYSTEM, ["server", "lisen"], "127.0.0.1:1"),
         SYSTEM, "/server/lisen"),
    Case("system: unsupported version", set_json(SYSTEM, ["version"], 99), SYSTEM, "/version"),
    Case("system: missing kinematics file", removed("robot/psm_lnd400006.json"), SYSTEM,
         "/robot/kinematics"),
    Case("system: missing firmware_sim file", removed("firmware_sim.json"), SYSTEM,
         "/robot_io/sim"),
    Case("system: image size not the stereo file's",
         set_json(SYSTEM, ["calibration", "image_size_px"], [1280, 720]),
         "calibration/stereo.yaml", "image_size", also_run=True),
    # The robot kinematics.
    Case("kinematics: truncated JSON", truncated("robot/psm_lnd400006.json"),
         "robot/psm_lnd400006.json", ""),
    Case("kinematics: wrong type",
         set_json("robot/psm_lnd400006.json", ["joints", 2, "upper"], "far"),
         "robot/psm_lnd400006.json", "/joints/2/upper"),
    Case("kinematics: lower limit above upper",
         set_json("robot/psm_lnd400006.json", ["joints", 0, "lower"], 2.0),
         "robot/psm_lnd400006.json", "/joints/0"),
    # The simulated arm (sim backend).
    Case("firmware_sim: truncated JSON", truncated("firmware_sim.json"), "firmware_sim.json", "",
         also_run=True),
    Case("firmware_sim: out-of-range watchdog",
         set_json("firmware_sim.json", ["arm", "watchdog_timeout_s"], -1.0),
         "firmware_sim.json", "/arm/watchdog_timeout_s"),
    # Vision and task.
    Case("vision: truncated JSON", truncated("vision/vision.json"), "vision/vision.json", "",
         args=("--vision", "{root}/vision/vision.json")),
    Case("vision: wrong type", set_json("vision/vision.json", ["needle", "arc_length_m"], [1]),
         "vision/vision.json", "/needle/arc_length_m", args=("--vision", "{root}/vision/vision.json")),
    Case("vision: out-of-range number",
         set_json("vision/vision.json", ["needle", "arc_length_m"], -0.026),
         "vision/vision.json", "/needle/arc_length_m", args=("--vision", "{root}/vision/vision.json")),
    Case("task: truncated JSON", truncated("task.json"), "task.json", "", also_run=True,
         args=("--task", "{root}/task.json")),
    Case("task: wrong type", set_json("task.json", ["follow", "offset_W_z_m"], "high"),
         "task.json", "/follow/offset_W_z_m", args=("--task", "{root}/task.json")),
    Case("task: out-of-range number",
         set_json("task.json", ["pbvs", "max_speed_m_s"], 1e9),
         "task.json", "/pbvs/max_speed_m_s", args=("--task", "{root}/task.json")),
    Case("task: missing file", removed("task.json"), "task.json", "",
         args=("--task", "{root}/task.json")),
    # The simulated scene and endoscope.
    Case("scene: truncated JSON", truncated("sim/scene.json"), "sim/scene.json", "",
         args=("--scene", "{root}/sim/scene.json")),
    Case("scene: wrong type", set_json("sim/scene.json", ["workspace", "square_size_m"], True),
         "sim/scene.json", "/workspace/square_size_m", args=("--scene", "{root}/sim/scene.json")),
    Case("camera: truncated JSON", truncated("sim/renderer.json"), "sim/renderer.json", "",
         args=("--camera", "{root}/sim/renderer.json")),
    Case("camera: out-of-range frame rate", set_json("sim/renderer.json", ["frame_rate_hz"], 0.0),
         "sim/renderer.json", "/frame_rate_hz", args=("--camera", "{root}/sim/renderer.json")),
    Case("camera: resolution not the calibration's",
         set_json("sim/renderer.json", ["resolution_px"], [1280, 720]),
         "sim/renderer.json", "/resolution_px", also_run=True,
         args=("--camera", "{root}/sim/renderer.json")),
    Case("camera model: truncated YAML",
         replace_text("cameras/sim_endoscope.yaml", "K1: !!opencv-matrix", "K1: [1, 2"),
         "cameras/sim_endoscope.yaml", None, args=("--camera", "{root}/sim/renderer.json")),
    # Calibration.
    Case("stereo: truncated YAML", replace_text("calibration/stereo.yaml", "K1:", "K1: [1, 2\nX:"),
         "calibration/stereo.yaml", None, also_run=True),
    Case("stereo: missing key", replace_text("calibration/stereo.yaml", "K2:", "K9:"),
         "calibration/stereo.yaml", "K2"),
    Case("X_EW: not a rigid transform",
         written("calibration/X_EW.yaml",
                 "%YAML:1.0\nX_EW: !!opencv-matrix\n  rows: 4\n  cols: 4\n  dt: d\n"
                 "  data: [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"),
         "calibration/X_EW.yaml", "X_EW"),
    Case("X_RW: missing file", removed("calibration/X_RW.yaml"), SYSTEM, "/calibration/X_RW"),
    # The camera section: bad fields are config errors; a camera that cannot be
    # opened, or whose images are not the calibrated size, is a "camera" error naming the eye.
    Case("camera section: unknown source", set_json(SYSTEM, ["camera"], {"source": "webcam"}),
         SYSTEM, "/camera/source"),
    Case("camera section: video without its right eye",
         set_json(SYSTEM, ["camera"], {"source": "video", "left": "rec/left.avi"}),
         SYSTEM, "/camera/right"),
    Case("camera: video file missing",
         set_json(SYSTEM, ["camera"], {"source": "video", "left": "rec/left.avi",
                                       "right": "rec/right.avi"}),
         SYSTEM, None, also_run=True, code="camera", message_has=("left stream", "does not exist")),
    Case("camera: V4L2 device missing",
         set_json(SYSTEM, ["camera"], {"source": "device", "left": "/dev/needlepick-no-video0",
                                       "right": "/dev/needlepick-no-video1"}),
         SYSTEM, None, code="camera", message_has=("left stream", "/dev/needlepick-no-video0")),
    Case("camera: images not the calibrated size", images(320, 240), SYSTEM, None, also_run=True,
         code="camera", message_has=("left image", "320x240", "expected 640x480")),
    Case("camera: video not the calibrated size", video(320, 240), SYSTEM, None, also_run=True,
         code="camera", message_has=("left stream", "320x240", "expected 640x480")),

    Case("camera section: mcap without its recording",
         set_json(SYSTEM, ["camera"], {"source": "mcap"}), SYSTEM, "/camera/file"),
    Case("camera section: mcap recording missing",
         set_json(SYSTEM, ["camera"], {"source": "mcap", "file": "rec/none.mcap"}), SYSTEM,
         "/camera/file"),
    Case("camera: mcap file that is not MCAP",
         lambda root: (written("rec.mcap", "not a recording")(root),
                       set_json(SYSTEM, ["camera"], {"source": "mcap", "file": "rec.mcap"})(root)),
         SYSTEM, None, code="camera", message_has=("rec.mcap", "not an MCAP file")),
    Case("camera: mcap recording without the right eye",
         recording(640, 480, topics=("/camera/left/image", "/robot/joints")), SYSTEM, None,
         also_run=True, code="camera",
         message_has=("rec.mcap", "has no channel /camera/right/image", "/robot/joints")),
    Case("camera: mcap images not the calibrated size", recording(320, 240), SYSTEM, None,
         also_run=True, code="camera",
         message_has=("320x240 images on /camera/left/image", "expected 640x480")),
    # A backend that cannot configure stops `run` (never threads on a robot that is not there).
    Case("robot: dvrk port taken", dvrk_port_taken, SYSTEM, None, code="robot",
         message_has=("robot configure",), run_only=True),
]


def run_needlepick(binary: str, args: list[str], timeout_s: float) -> tuple[int, str, str]:
    p = subprocess.run([binary, "run", "--listen", "127.0.0.1:0", "--token", "config-test-token"]
                       + args, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                       timeout=timeout_s)
    return p.returncode, p.stdout, p.stderr


def check_refusal(case: Case, root: pathlib.Path, code: int, out: str) -> list[str]:
    """What is wrong with a refusal ([] when it is right)."""
    problems = []
    if code == 0:
        problems.append("exit code 0")
    lines = [l for l in out.splitlines() if l.strip()]
    if len(lines) != 1:
        return problems + [f"expected one JSON line on stdout, got {out!r}"]
    try:
        err = json.loads(lines[0]).get("error")
    except json.JSONDecodeError:
        return problems + [f"stdout is not JSON: {out!r}"]
    if not isinstance(err, dict):
        return problems + [f"no error object: {lines[0]}"]
    if err.get("code") != case.code:
        problems.append(f"code {err.get('code')!r}, expected {case.code!r}")
    if case.code != "config":
        message = err.get("message", "")
        for part in case.message_has:
            if part not in message:
                problems.append(f"message does not name {part!r}: {message!r}")
        return problems
    want_file = str(root / case.file)
    got_file = err.get("file", "")
    if os.path.normpath(got_file) != os.path.normpath(want_file):
        problems.append(f"file {got_file!r}, expected {want_file!r}")
    message = err.get("message", "")
    if os.path.basename(case.file) not in message:
        problems.append(f"message does not name {case.file}: {message!r}")
    if case.field is not None:
        got_field = err.get("field")
        if case.field == "":
            if got_field not in ("", None):
                problems.append(f"field {got_field!r}, expected the whole file")
        elif got_field is None or not str(got_field).startswith(case.field):
            problems.append(f"field {got_field!r}, expected {case.field!r}")
        elif case.field not in message:
            problems.append(f"message does not name {case.field}: {message!r}")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", required=True)
    ap.add_argument("--config-dir", required=True, help="the shipped config/ directory")
    ap.add_argument("--timeout", type=float, default=60.0, help="backstop per invocation, s")
    args = ap.parse_args()
    binary = os.path.abspath(args.binary)
    BINARY.append(binary)
    failed: list[str] = []
    runs = 0
    with tempfile.TemporaryDirectory(prefix="needlepick_config_test_") as tmp:
        # The shipped configuration loads (so that each case below fails for its own reason).
        root = pathlib.Path(tmp) / "ok"
        shutil.copytree(args.config_dir, root)
        code, out, err = run_needlepick(binary, ["--check", "--config", str(root / SYSTEM)],
                                        args.timeout)
        ok = code == 0 and json.loads(out).get("ok") is True
        print(f"[{'  OK  ' if ok else ' FAIL '}] the shipped configuration passes run --check", flush=True)
        if not ok:
            print(f"         exit {code}: {out.strip()} {err.strip()[-400:]}")
            failed.append("shipped configuration")
        # --listen, else $NEEDLEPICK_LISTEN, else the system file; `health` reads the same
        # variable (the container's HEALTHCHECK checks where its controller listens).
        env = dict(os.environ, NEEDLEPICK_LISTEN="127.0.0.1:18123")
        listens = []
        for extra in ([], ["--listen", "127.0.0.1:18124"]):
            p = subprocess.run([binary, "run", "--check", "--config", str(root / SYSTEM)] + extra,
                               env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                               timeout=args.timeout)
            listens.append(json.loads(p.stdout).get("listen") if p.returncode == 0 else p.stdout)
        h = subprocess.run([binary, "health", "--timeout", "500"],
                           env=dict(os.environ, NEEDLEPICK_LISTEN="127.0.0.1:1"),
                           stdin=subprocess.DEVNULL, capture_output=True, text=True,
                           timeout=args.timeout)
        bad = subprocess.run([binary, "run", "--check", "--config", str(root / SYSTEM)],
                             env=dict(os.environ, NEEDLEPICK_LISTEN="127.0.0.1"),
                             stdin=subprocess.DEVNULL, capture_output=True, text=True,
                             timeout=args.timeout)
        ok = (listens == ["127.0.0.1:18123", "127.0.0.1:18124"] and h.returncode == 1
              and "127.0.0.1:1" in h.stdout and bad.returncode != 0
              and "NEEDLEPICK_LISTEN must be HOST:PORT" in bad.stdout)
        print(f"[{'  OK  ' if ok else ' FAIL '}] listen: --listen, else $NEEDLEPICK_LISTEN "
              "(run and health)", flush=True)
        print(f"         run --check listens {listens}; health exit {h.returncode}: "
              f"{h.stdout.strip()[:200]}; a bad NEEDLEPICK_LISTEN: {bad.stdout.strip()[:200]}",
              flush=True)
        if not ok:
            failed.append("listen from the environment")
        for i, case in enumerate(CASES):
            root = pathlib.Path(tmp) / f"case{i}"
            shutil.copytree(args.config_dir, root)
            case.mutate(root)
            extra = [a.format(root=root) for a in case.args]
            modes = ([] if case.run_only else [["--check"]]) + \
                ([[]] if case.also_run or case.run_only else [])
            for mode in modes:
                label = f"{case.name} ({'run --check' if mode else 'run'})"
                runs += 1
                try:
                    code, out, err = run_needlepick(
                        binary, mode + ["--config", str(root / SYSTEM)] + extra, args.timeout)
                except subprocess.TimeoutExpired:
                    print(f"[ FAIL ] {label}: no refusal within {args.timeout:.0f} s", flush=True)
                    failed.append(label)
                    continue
                problems = check_refusal(case, root, code, out)
                if not mode and '"url"' in out:
                    problems.append("it served before refusing")
                print(f"[{'  OK  ' if not problems else ' FAIL '}] {label}", flush=True)
                line = out.strip().splitlines()[-1] if out.strip() else ""
                print(f"         exit {code}: {line[:300]}", flush=True)
                if problems:
                    print("         " + "; ".join(problems), flush=True)
                    failed.append(label)
    print(json.dumps({"cases": len(CASES), "invocations": runs, "failed": failed}), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
