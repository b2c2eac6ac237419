"""Render a screenshot of the Rerun viewer showing an .rrd, headless.

The SDK's bundled web viewer serves the recording (``rerun FILE --web-viewer``);
headless Chromium draws it (WebGL through SwiftShader, no GPU, no display),
driven over the DevTools protocol so the shot waits in real time for the
viewer's wasm and the data to load (``--screenshot`` with a virtual time
budget fires before the wasm is fetched). The viewer opens at the latest data,
so the shot shows the episodes' last cycle, as a user first sees them.

    python3 scripts/screenshot_rerun.py runs/NAME/rerun/antipodal-s1-e0-orders.rrd docs/rerun_episode.png

Needs the ``rerun`` CLI of rerun-sdk, ``chromium`` (Debian: ``apt-get install -y chromium``) and the
``websockets`` package.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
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

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float) -> None:
    end = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            if time.monotonic() > end:
                raise SystemExit(f"screenshot_rerun: {url} did not answer within {timeout:.0f} s")
            time.sleep(0.3)


class DevTools:
    """Minimal Chrome DevTools Protocol client over one page's websocket."""

    def __init__(self, ws_url: str):
        from websockets.sync.client import connect

        self.ws = connect(ws_url, max_size=None, open_timeout=20).__enter__()
        self.next_id = 0

    def call(self, method: str, timeout: float = 60.0, **params) -> dict:
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.monotonic())))
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise SystemExit(f"screenshot_rerun: {method} failed: {msg['error']}")
                return msg.get("result", {})

    def close(self) -> None:
        self.ws.close()


def settle(cdp: DevTools, limit: float, every: float = 8.0) -> None:
    """Wait until two screenshots ``every`` s apart are identical (the viewer has loaded and drawn), at most
    ``limit`` s: a fixed wait is too short on a loaded machine and wasteful on an idle one."""
    end, last = time.monotonic() + limit, None
    time.sleep(every)
    while time.monotonic() < end:
        shot = cdp.call("Page.captureScreenshot", format="png", timeout=300)["data"]
        if shot == last:
            return
        last = shot
        time.sleep(every)


def screenshot(rrd: Path, png: Path, *, width: int = 1600, height: int = 1000, wait: float = 240.0,
               chromium: str = "chromium") -> None:
    rerun_exe = shutil.which("rerun") or sys.exit("screenshot_rerun: no `rerun` CLI on PATH (pip install rerun-sdk)")
    chrome_exe = shutil.which(chromium) or sys.exit(f"screenshot_rerun: no {chromium!r} (apt-get install -y chromium)")
    web, grpc, devtools = free_port(), free_port(), free_port()
    procs = []
    profile = tempfile.mkdtemp(prefix="grare-chromium-")
    try:
        procs.append(subprocess.Popen([rerun_exe, str(rrd), "--web-viewer", "--web-viewer-port", str(web),
                                       "--port", str(grpc), "--renderer", "webgl", "--bind", "127.0.0.1"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        wait_http(f"http://127.0.0.1:{web}", 60)
        procs.append(subprocess.Popen([chrome_exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                       f"--window-size={width},{height}", f"--remote-debugging-port={devtools}",
                                       "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
        wait_http(f"http://127.0.0.1:{devtools}/json/version", 30)
        with urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json/list") as fh:
            page = next(t for t in json.load(fh) if t["type"] == "page")
        cdp = DevTools(page["webSocketDebuggerUrl"])
        cdp.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        proxy = f"rerun+http://127.0.0.1:{grpc}/proxy"
        cdp.call("Page.navigate", url=f"http://127.0.0.1:{web}/?url={urllib.parse.quote(proxy, safe='')}"
                                      f"&renderer=webgl")
        settle(cdp, wait)  # the wasm viewer loads, ingests the recording and draws (SwiftShader is slow)
        shot = cdp.call("Page.captureScreenshot", format="png", timeout=300)
        cdp.close()
        png.parent.mkdir(parents=True, exist_ok=True)
        png.write_bytes(base64.b64decode(shot["data"]))
    finally:
        for p in reversed(procs):  # the process groups started here: `rerun` runs the viewer as a child
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
        shutil.rmtree(profile, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd", type=Path, help="the recording (.rrd)")
    ap.add_argument("png", type=Path, help="where the screenshot goes")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument("--wait", type=float, default=240.0, help="at most this many seconds for the viewer to load and "
                    "draw, and again after moving the time cursor (default 240)")
    ap.add_argument("--chromium", default="chromium", help="browser executable (default: chromium)")
    args = ap.parse_args(argv)
    if not args.rrd.is_file():
        print(f"screenshot_rerun: no such recording {args.rrd}", file=sys.stderr)
        return 2
    screenshot(args.rrd, args.png, width=args.width, height=args.height, wait=args.wait, chromium=args.chromium)
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
