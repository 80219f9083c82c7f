#!/usr/bin/python3
"""A relocatable installation: `cmake --install` into a temporary prefix, the prefix moved
elsewhere, and the installed executables run from there with the source and build trees hidden.

    tests/integration/install_test.py --cmake cmake --build-dir build --source-dir .

Checks, each printed on its own line:
  layout        bin/needlepick, bin/firmware_sim, share/needlepick/config (configs, schemas,
                calibration) and share/needlepick/web (the page, its vendored files, the
                Foxglove layout), without the npm package files or the test tools
  no_paths      neither binary contains the source or the build directory's path
  check         the moved `needlepick run --check` exits 0 and loads the moved prefix's files
  serve         the moved `needlepick run --listen 127.0.0.1:0 --token T` serves the page, every
                file the page loads (its script and link tags, its import map, and the modules
                those import, followed transitively) and /api/status; SIGTERM ends it with 0
  firmware_sim  the moved firmware_sim streams with its shipped config until SIGTERM (exit 0)
  no_data       the binary copied without its share/ refuses with error "data_dir", naming
                where it looked
  data_dir_env  NEEDLEPICK_DATA_DIR points the binary at another copy of the data; a directory
                that does not exist is refused naming it

The executables run with the current directory in an empty temporary directory, without
NEEDLEPICK_* variables and, where the kernel allows a user mount namespace (`unshare`), with an
empty tmpfs mounted over the source tree (and the build tree) so that nothing there can be read.
Exit 0 when every check held, 1 otherwise; a JSON summary on the last line.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from typing import Callable, Optional

TOKEN = "install-test-token-0123"


class CheckFailed(AssertionError):
    pass


def expect(condition: bool, message: str) -> None:
    if not condition:
        raise CheckFailed(message)


def clean_env(**extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NEEDLEPICK_")}
    env.update(extra)
    return env


class Hider:
    """Runs commands in a mount namespace where `hidden` directories are empty tmpfs mounts."""

    def __init__(self, hidden: list[pathlib.Path]):
        self.hidden = hidden
        self.prefix: list[str] = []
        self.reason = ""
        unshare = shutil.which("unshare")
        if unshare is None:
            self.reason = "no unshare"
            return
        script = ('set -e; while [ "$1" != -- ]; do mount -t tmpfs -o size=1m needlepick-hidden '
                  '"$1"; shift; done; shift; exec "$@"')
        candidate = [unshare, "--mount", "--map-root-user", "/bin/sh", "-c", script, "sh"]
        candidate += [str(d) for d in hidden] + ["--"]
        probe = candidate + ["/bin/sh", "-c",
                             " && ".join(f'[ -z "$(ls -A "{d}")" ]' for d in hidden)]
        r = subprocess.run(probe, capture_output=True, text=True)
        if r.returncode == 0:
            self.prefix = candidate
        else:
            self.reason = f"unshare refused ({r.stderr.strip() or r.returncode})"

    @property
    def active(self) -> bool:
        return bool(self.prefix)

    def wrap(self, cmd: list[str]) -> list[str]:
        return self.prefix + cmd


def run_json(hider: Hider, cmd: list[str], cwd: pathlib.Path, env: dict,
             timeout_s: float = 120.0) -> tuple[int, dict, str]:
    r = subprocess.run(hider.wrap(cmd), cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout_s)
    line = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    try:
        doc = json.loads(line) if line else {}
    except json.JSONDecodeError:
        doc = {}
    return r.returncode, doc, f"stdout {r.stdout[-600:]!r} stderr {r.stderr[-600:]!r}"


def read_first_line(proc: subprocess.Popen, timeout_s: float) -> str:
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    os.set_blocking(fd, False)
    data = b""
    deadline = time.monotonic() + timeout_s
    while b"\n" not in data:
        if time.monotonic() > deadline:
            raise CheckFailed(f"no start-up line within {timeout_s:.0f} s (got {data!r})")
        if proc.poll() is not None and not data:
            raise CheckFailed(f"exited with {proc.returncode} before its start-up line")
        try:
            chunk = os.read(fd, 4096)
        except BlockingIOError:
            time.sleep(0.05)
            continue
        if not chunk:
            raise CheckFailed(f"stdout closed before the start-up line (got {data!r})")
        data += chunk
    return data.split(b"\n", 1)[0].decode()


def http_get(port: int, path: str) -> tuple[int, bytes, str]:
    url = f"http://127.0.0.1:{port}{path}"
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read(), r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        return e.code, e.read(), ""


def page_requests(index_html: str) -> tuple[list[str], dict]:
    """The absolute paths index.html loads and its import map."""
    paths = re.findall(r'(?:src|href)="(/[^"]*)"', index_html)
    m = re.search(r'<script type="importmap">(.*?)</script>', index_html, re.S)
    imports = json.loads(m.group(1))["imports"] if m else {}
    return paths, imports


MODULE_SPECIFIERS = re.compile(
    r"""(?:\bfrom\s*|\bimport\s*\(\s*|\bimport\s+)(['"])([^'"\n]+)\1""")


def resolve_specifier(spec: str, importer: str, imports: dict) -> Optional[str]:
    if spec.startswith(("./", "../", "/")):
        return urllib.parse.urljoin(importer, spec)
    if spec in imports:
        return imports[spec]
    for key, target in imports.items():
        if key.endswith("/") and spec.startswith(key):
            return target + spec[len(key):]
    return None


class Checks:
    def __init__(self) -> None:
        self.results: dict[str, str] = {}

    def run(self, name: str, fn: Callable[[], str]) -> None:
        start = time.monotonic()
        try:
            detail = fn()
            self.results[name] = "ok"
            print(f"install_test: {name}: ok ({time.monotonic() - start:.1f} s) {detail}",
                  flush=True)
        except (CheckFailed, subprocess.TimeoutExpired, OSError) as e:
            self.results[name] = f"FAILED: {e}"
            print(f"install_test: {name}: FAILED: {e}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cmake", required=True)
    ap.add_argument("--build-dir", required=True, type=pathlib.Path)
    ap.add_argument("--source-dir", required=True, type=pathlib.Path)
    ap.add_argument("--sanitized", action="store_true",
                    help="a sanitizer build: its instrumentation keeps source paths (such a build "
                         "is for tests and never installed), so no_paths is not checked")
    a = ap.parse_args()
    source_dir = a.source_dir.resolve()
    build_dir = a.build_dir.resolve()

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="needlepick-install-test-"))
    checks = Checks()
    hider: Optional[Hider] = None
    try:
        staging = tmp / "staging"
        r = subprocess.run([a.cmake, "--install", str(build_dir), "--prefix", str(staging)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            print(f"install_test: cmake --install failed: {r.stdout[-800:]} {r.stderr[-800:]}")
            return 1
        # Moved: nothing may still point at where it was installed.
        prefix = tmp / "elsewhere" / "relocated"
        prefix.parent.mkdir()
        shutil.move(str(staging), str(prefix))
        data = prefix / "share" / "needlepick"
        binary = prefix / "bin" / "needlepick"
        firmware_sim = prefix / "bin" / "firmware_sim"
        cwd = tmp / "cwd"
        cwd.mkdir()

        hidden = [source_dir]
        if not build_dir.is_relative_to(source_dir):
            hidden.append(build_dir)
        hider = Hider(hidden)
        print("install_test: source tree " + (f"hidden ({', '.join(map(str, hidden))})"
              if hider.active else f"NOT hidden: {hider.reason}; the path checks still hold"),
              flush=True)

        def layout() -> str:
            expected = ["bin/needlepick", "bin/firmware_sim",
                        "share/needlepick/config/system.sim.json",
                        "share/needlepick/config/firmware_sim.json",
                        "share/needlepick/config/schemas/system.schema.json",
                        "share/needlepick/config/calibration/stereo.yaml",
                        "share/needlepick/config/dvrk/streamer-PSM1.json",
                        "share/needlepick/web/index.html", "share/needlepick/web/app.js",
                        "share/needlepick/web/foxglove_layout.json"]
            missing = [p for p in expected if not (prefix / p).is_file()]
            expect(not missing, f"missing from the installation: {missing}")
            for exe in ("bin/needlepick", "bin/firmware_sim"):
                expect(os.access(prefix / exe, os.X_OK), f"{exe} is not executable")
            shipped = sorted(p.relative_to(source_dir / "config").as_posix()
                             for p in (source_dir / "config").rglob("*") if p.is_file())
            installed = sorted(p.relative_to(data / "config").as_posix()
                               for p in (data / "config").rglob("*") if p.is_file())
            expect(installed == shipped, "share/needlepick/config differs from config/: "
                   f"missing {sorted(set(shipped) - set(installed))}, "
                   f"extra {sorted(set(installed) - set(shipped))}")
            web = data / "web"
            dev = [p for p in ("package.json", "package-lock.json", "node_modules/.bin",
                               "node_modules/ws", "node_modules/playwright-core",
                               "node_modules/@foxglove", "node_modules/@mcap")
                   if (web / p).exists()]
            expect(not dev, f"development files installed under web/: {dev}")
            top = sorted(p.name for p in prefix.iterdir())
            expect(top == ["bin", "share"], f"the prefix holds {top}, not just bin and share")
            return f"{len(installed)} config files"

        def no_paths() -> str:
            if a.sanitized:
                return "not checked: a sanitizer build (its instrumentation names the sources)"
            needles = {str(source_dir), str(build_dir), str(a.source_dir.absolute()),
                       str(a.build_dir.absolute())}
            counts = {}
            for exe in (binary, firmware_sim):
                blob = exe.read_bytes()
                for needle in needles:
                    n = blob.count(needle.encode())
                    if n:
                        counts[f"{exe.name}: {needle}"] = n
            expect(not counts, f"the binaries name build-machine paths: {counts}")
            return f"searched for {sorted(needles)}"

        def check() -> str:
            code, doc, out = run_json(hider, [str(binary), "run", "--check"], cwd, clean_env())
            expect(code == 0 and doc.get("ok") is True, f"run --check exited {code}: {out}")
            config = pathlib.Path(doc.get("config", ""))
            expect(config == data / "config" / "system.sim.json",
                   f"run --check loaded {config}, not the moved prefix's system.sim.json")
            stereo = pathlib.Path(doc["calibration"]["stereo"])
            expect(stereo.is_relative_to(data / "config"),
                   f"the calibration came from {stereo}, outside the moved prefix")
            return f"config {config}"

        def serve() -> str:
            # stderr to a file: the controller logs while it runs, and a full pipe would block it.
            log = tempfile.TemporaryFile(mode="w+")
            proc = subprocess.Popen(
                hider.wrap([str(binary), "run", "--listen", "127.0.0.1:0", "--token", TOKEN]),
                cwd=cwd, env=clean_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=log)
            try:
                line = read_first_line(proc, 90.0)
                info = json.loads(line)
                expect("error" not in info, f"run refused to start: {line}")
                port = int(info["listen"].rpartition(":")[2])
                status, body, _ = http_get(port, "/")
                expect(status == 200, f"GET / answered {status}")
                expect(body == (data / "web" / "index.html").read_bytes(),
                       "GET / is not the installed index.html")
                paths, imports = page_requests(body.decode())
                expect(imports, "index.html has no import map")
                queue = paths + list(imports.values())
                queue = [p for p in queue if not p.endswith("/")]
                seen: set[str] = set()
                while queue:
                    path = queue.pop()
                    if path in seen:
                        continue
                    seen.add(path)
                    status, content, _ = http_get(port, path)
                    expect(status == 200, f"GET {path} (loaded by the page) answered {status}")
                    if path.endswith(".js"):
                        for _, spec in MODULE_SPECIFIERS.findall(content.decode("utf-8",
                                                                                "replace")):
                            target = resolve_specifier(spec, path, imports)
                            expect(target is not None,
                                   f"{path} imports {spec!r}, which the import map does not map")
                            queue.append(target)
                status, content, _ = http_get(port, "/foxglove_layout.json")
                expect(status == 200, f"GET /foxglove_layout.json answered {status}")
                status, content, _ = http_get(port, "/api/status")
                expect(status == 200, f"GET /api/status answered {status}")
                state = json.loads(content).get("task_state")
                expect(isinstance(state, str) and state, f"/api/status has no task_state: "
                       f"{content[:200]!r}")
                proc.send_signal(signal.SIGTERM)
                code = proc.wait(15)
                log.seek(0)
                expect(code == 0, f"run exited {code} after SIGTERM: {log.read()[-600:]!r}")
                return f"{len(seen)} page files, task_state {state}"
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(10)
                log.close()

        def firmware_sim_streams() -> str:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
                sink.bind(("127.0.0.1", 0))
                sink.settimeout(20.0)
                port = sink.getsockname()[1]
                shipped = (data / "config" / "dvrk" / "streamer-PSM1.json").read_text()
                expect('"port": "48051"' in shipped, "streamer-PSM1.json has no port 48051")
                streamer = tmp / "streamer-PSM1.json"
                streamer.write_text(shipped.replace('"port": "48051"', f'"port": "{port}"'))
                proc = subprocess.Popen(
                    hider.wrap([str(firmware_sim), "--streamer-config", str(streamer)]),
                    cwd=cwd, env=clean_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True)
                try:
                    try:
                        datagram, _ = sink.recvfrom(65536)
                    except socket.timeout:
                        raise CheckFailed("no datagram from firmware_sim within 20 s") from None
                    expect(datagram.startswith(b"{"), f"not a JSON datagram: {datagram[:80]!r}")
                    proc.send_signal(signal.SIGTERM)
                    out, err = proc.communicate(timeout=15)
                    expect(proc.returncode == 0, f"firmware_sim exited {proc.returncode}: {err}")
                    used = str(data / "config" / "firmware_sim.json")
                    expect(used in err, f"firmware_sim did not say it used {used}: {err[-400:]}")
                    return "streamed, config from the moved prefix"
                finally:
                    if proc.poll() is None:
                        proc.kill()
                        proc.wait(10)

        def no_data() -> str:
            lonely = tmp / "lonely" / "bin"
            lonely.mkdir(parents=True)
            shutil.copy2(binary, lonely / "needlepick")
            code, doc, out = run_json(hider, [str(lonely / "needlepick"), "run", "--check"], cwd,
                                      clean_env())
            err = doc.get("error", {})
            expect(code != 0 and err.get("code") == "data_dir",
                   f"a binary without share/ did not refuse with data_dir: {code} {out}")
            looked = str(tmp / "lonely" / "share" / "needlepick")
            expect(looked in err.get("message", ""),
                   f"the error does not name {looked}: {err.get('message')}")
            return err["message"]

        def data_dir_env() -> str:
            other = tmp / "other-data"
            shutil.copytree(data, other)
            code, doc, out = run_json(hider, [str(binary), "run", "--check"], cwd,
                                      clean_env(NEEDLEPICK_DATA_DIR=str(other)))
            expect(code == 0 and pathlib.Path(doc.get("config", "")) ==
                   other / "config" / "system.sim.json",
                   f"NEEDLEPICK_DATA_DIR={other} was not used: {code} {out}")
            missing = tmp / "no-such-dir"
            code, doc, out = run_json(hider, [str(binary), "run", "--check"], cwd,
                                      clean_env(NEEDLEPICK_DATA_DIR=str(missing)))
            err = doc.get("error", {})
            expect(code != 0 and err.get("code") == "data_dir" and
                   str(missing) in err.get("message", ""),
                   f"NEEDLEPICK_DATA_DIR={missing} was not refused naming it: {code} {out}")
            return "override used, missing one refused"

        checks.run("layout", layout)
        checks.run("no_paths", no_paths)
        checks.run("check", check)
        checks.run("serve", serve)
        checks.run("firmware_sim", firmware_sim_streams)
        checks.run("no_data", no_data)
        checks.run("data_dir_env", data_dir_env)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    ok = all(v == "ok" for v in checks.results.values())
    print(json.dumps({"ok": ok, "source_hidden": hider is not None and hider.active,
                      "checks": checks.results}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
