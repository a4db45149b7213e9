"""Screenshot of a `bodyx-eval view` recording's layout, as a person first sees it.

    .venv/bin/python scripts/screenshot_view.py /tmp/view-shot.rrd docs/view.png

The committed docs/view-TAB.png, one per tab, are made from a fresh `make demo` (its
`datasets/paper-seed0` and `reports/demo`) and a dense run on seed 0 into the demo's report,
opened on each tab with `--tab`, at 1920 x 1080:

    .venv/bin/bodyx-eval dense datasets/paper-seed0 --out reports/demo/dense
    for tab in dataset evaluation dense; do
      .venv/bin/bodyx-eval view datasets/paper-seed0 --results reports/demo --episodes 0,1 \
          --stride 5 --tab $tab --out /tmp/view-$tab.rrd
      .venv/bin/python scripts/screenshot_view.py /tmp/view-$tab.rrd docs/view-$tab.png \
          --size 1920x1080 --wait 90
    done

Serves the recording with rerun's own web viewer (`rerun FILE --serve-web`), opens it in
headless Chromium (Debian package `chromium`; software GL through SwiftShader, so no GPU
or display is needed), waits for the viewer to load and draw (slow on a busy 2-core
machine: the wait is real time, not a readiness signal, because the viewer gives none a
page can observe), and saves `Page.captureScreenshot` over the DevTools protocol.

A developer tool: the package never imports it and the tests never run it. It binds only
to 127.0.0.1 and stops every process it started (by process group, in `finally`). The
DevTools websocket is spoken with the standard library alone (a text frame out, frames in),
so the script needs nothing beyond the project's virtualenv and Chromium.
"""
from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

HOST = "127.0.0.1"
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-first-run",
    "--no-default-browser-check",
    "--hide-scrollbars",
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="the .rrd to show")
    parser.add_argument("png", type=Path, help="where to write the screenshot")
    parser.add_argument("--size", default="1600x1000", help="window size WIDTHxHEIGHT (default 1600x1000)")
    parser.add_argument("--wait", type=float, default=60.0, help="seconds to let the viewer load and draw (default 60)")
    args = parser.parse_args(argv)
    if not args.recording.is_file():
        parser.error(f"{args.recording}: no such recording")
    width, height = (int(v) for v in args.size.lower().split("x"))
    png = screenshot(args.recording, width, height, args.wait)
    args.png.parent.mkdir(parents=True, exist_ok=True)
    args.png.write_bytes(png)
    print(f"wrote {args.png} ({width}x{height})", file=sys.stderr)
    return 0


def screenshot(recording: Path, width: int, height: int, wait_s: float) -> bytes:
    """PNG bytes of the web viewer showing `recording` in a `width` x `height` window."""
    web_port, grpc_port, devtools_port = _free_port(), _free_port(), _free_port()
    workdir = Path(tempfile.mkdtemp(prefix="bodyx-shot-"))
    started: list[subprocess.Popen] = []
    try:
        started.append(_start([_rerun(), str(recording), "--serve-web", "--bind", HOST,
                               "--web-viewer-port", str(web_port), "--port", str(grpc_port)], workdir / "rerun.log"))
        _wait_for_http(f"http://{HOST}:{web_port}/", timeout_s=60)
        proxy = urllib.parse.quote(f"rerun+http://{HOST}:{grpc_port}/proxy", safe="")
        url = f"http://{HOST}:{web_port}/?url={proxy}"
        started.append(_start([_chromium(), *CHROMIUM_FLAGS, f"--window-size={width},{height}",
                               f"--remote-debugging-port={devtools_port}", f"--user-data-dir={workdir / 'profile'}",
                               url], workdir / "chromium.log"))
        page = _page_target(devtools_port, timeout_s=60)
        time.sleep(wait_s)
        with DevTools(page["webSocketDebuggerUrl"]) as devtools:
            devtools.call("Emulation.setDeviceMetricsOverride",
                          {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
            time.sleep(2.0)  # one redraw at the exact size, in case the window's differed
            result = devtools.call("Page.captureScreenshot", {"format": "png"})
        return base64.b64decode(result["data"])
    finally:
        for process in reversed(started):
            _stop(process)
        shutil.rmtree(workdir, ignore_errors=True)


# ------------------------------------------------------------------------ processes
def _rerun() -> str:
    """The rerun CLI of this interpreter's environment (the version that wrote the file)."""
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if not found:
        sys.exit("screenshot_view: no `rerun` executable beside this Python or on PATH")
    return found


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if found := shutil.which(name):
            return found
    sys.exit("screenshot_view: no Chromium; install it with `apt-get install -y chromium`")


def _start(command: list[str], log: Path) -> subprocess.Popen:
    """Start `command` in a process group of its own, so its helpers stop with it."""
    with log.open("wb") as out:
        return subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)


def _stop(process: subprocess.Popen) -> None:
    """SIGTERM the process group `process` leads, SIGKILL it if it lingers."""
    for sig, grace in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            break
        try:
            process.wait(timeout=grace)
            break
        except subprocess.TimeoutExpired:
            continue


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def _wait_for_http(url: str, timeout_s: float) -> bytes:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as response:
                return response.read()
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url}: no answer within {timeout_s:.0f} s") from None
            time.sleep(0.5)


def _page_target(devtools_port: int, timeout_s: float) -> dict:
    """The DevTools target of the page Chromium opened."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            targets = json.loads(_wait_for_http(f"http://{HOST}:{devtools_port}/json/list", timeout_s=timeout_s))
            pages = [t for t in targets if t.get("type") == "page" and "webSocketDebuggerUrl" in t]
            if pages:
                return pages[0]
        except (TimeoutError, json.JSONDecodeError):
            pass
        if time.monotonic() > deadline:
            raise TimeoutError(f"Chromium opened no page within {timeout_s:.0f} s")
        time.sleep(0.5)


# ------------------------------------------------------------------------- DevTools
class DevTools:
    """A DevTools-protocol session over a minimal RFC 6455 websocket client."""

    def __init__(self, ws_url: str) -> None:
        parsed = urllib.parse.urlparse(ws_url)
        self.sock = socket.create_connection((parsed.hostname, parsed.port), timeout=120)
        self.next_id = 0
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {parsed.path} HTTP/1.1\r\nHost: {parsed.hostname}:{parsed.port}\r\n"
                           f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while not head.endswith(b"\r\n\r\n"):
            head += self._read(1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"DevTools refused the websocket: {head.decode(errors='replace').splitlines()[0]}")

    def __enter__(self) -> "DevTools":
        return self

    def __exit__(self, *exc: object) -> None:
        self.sock.close()

    def call(self, method: str, params: dict | None = None) -> dict:
        """Send one command and return its result (events that arrive meanwhile are skipped)."""
        self.next_id += 1
        self._send(json.dumps({"id": self.next_id, "method": method, "params": params or {}}).encode())
        while True:
            message = json.loads(self._receive())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]

    def _send(self, payload: bytes) -> None:
        """One final text frame; a client must mask what it sends."""
        n = len(payload)
        if n < 126:
            length = bytes([0x80 | n])
        elif n < 1 << 16:
            length = bytes([0x80 | 126]) + n.to_bytes(2, "big")
        else:
            length = bytes([0x80 | 127]) + n.to_bytes(8, "big")
        mask = os.urandom(4)
        self.sock.sendall(bytes([0x81]) + length + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def _receive(self) -> bytes:
        """One whole message (continuation frames joined); server frames are unmasked."""
        message = b""
        while True:
            first, second = self._read(2)
            n = second & 0x7F
            if n == 126:
                n = int.from_bytes(self._read(2), "big")
            elif n == 127:
                n = int.from_bytes(self._read(8), "big")
            payload = self._read(n)
            if first & 0x0F in (0x0, 0x1, 0x2):
                message += payload
                if first & 0x80:
                    return message
            elif first & 0x0F == 0x8:
                raise ConnectionError("DevTools closed the websocket")

    def _read(self, n: int) -> bytes:
        data = bytearray()
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            if not chunk:
                raise ConnectionError("DevTools websocket closed mid-frame")
            data += chunk
        return bytes(data)


if __name__ == "__main__":
    sys.exit(main())
