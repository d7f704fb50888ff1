"""Screenshot of the shipped Foxglove layout in a real Foxglove-protocol viewer (Lichtblick), headless.

A documentation tool, not part of the package or the test suite. It serves a
Lichtblick web build, the recording and ``docs/foxglove-layout.json`` from one
local HTTP server (with the byte ranges Lichtblick's remote-file reader asks
for), opens

    /?ds=remote-file&ds.url=<session.mcap>&layoutUrl=<layout.json>&time=<T>

in headless Chromium — the app imports the layout through the same code path
as *Layouts -> Import from file* — and saves a PNG through the Chrome DevTools
Protocol. It needs only Chromium (``apt-get install chromium``), a built
Lichtblick (``web/.webpack``; docs/foxglove.md, "Making the screenshot again") and the
``websockets`` package the tests already use.

    python docs/tools/screenshot_layout.py --app LICHTBLICK/web/.webpack \\
        --mcap run/session.mcap --out docs/foxglove-view.png

``--at`` picks the playback time (default: 1 s after the first collision, or
the end of the recording), so the message panels show the state then.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import datetime as dt
import functools
import http.server
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

LAYOUT = Path(__file__).resolve().parents[1] / "foxglove-layout.json"


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Static files from the app folder, plus ``/data/session.mcap`` and ``/data/layout.json``, with Range."""

    files: dict[str, Path] = {}

    def log_message(self, fmt: str, *args: Any) -> None:  # quiet
        pass

    def translate_path(self, path: str) -> str:
        clean = path.split("?", 1)[0]
        if clean in self.files:
            return str(self.files[clean])
        return super().translate_path(path)

    def send_head(self) -> Any:
        path = Path(self.translate_path(self.path))
        rng = self.headers.get("Range")
        if not path.is_file() or rng is None:
            return super().send_head()
        m = re.match(r"bytes=(\d*)-(\d*)$", rng.strip())
        size = path.stat().st_size
        if m is None:
            self.send_error(416)
            return None
        start = int(m[1]) if m[1] else max(0, size - int(m[2] or 0))
        end = min(int(m[2]), size - 1) if m[1] and m[2] else size - 1
        f = path.open("rb")
        f.seek(start)
        self.send_response(206)
        self.send_header("Content-Type", self.guess_type(str(path)))
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Content-Length", str(end - start + 1))
        self.end_headers()
        return io.BytesIO(f.read(end - start + 1))

    def end_headers(self) -> None:
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Cache-Control", "no-store")
        super().end_headers()


def _serve(app: Path, mcap: Path, layout: Path) -> http.server.ThreadingHTTPServer:
    handler = functools.partial(type("H", (_Handler,), {"files": {"/data/session.mcap": mcap,
                                                                  "/data/layout.json": layout}}),
                                directory=str(app))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def _default_time_ns(mcap: Path, after_s: float) -> int:
    """``after_s`` after the first collision event (else the last message), as a log time (ns)."""
    from mcap.reader import make_reader

    with mcap.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        end = summary.statistics.message_end_time if summary and summary.statistics else 0
        for _schema, _channel, message in reader.iter_messages(topics=["/slave/collision"]):
            return min(end, message.log_time + int(after_s * 1e9))
    return int(end)


def _rfc3339(ns: int) -> str:
    t = dt.datetime.fromtimestamp(ns // 1_000_000_000, tz=dt.timezone.utc)
    return t.strftime("%Y-%m-%dT%H:%M:%S") + f".{ns % 1_000_000_000:09d}Z"


class _Cdp:
    """A minimal Chrome DevTools Protocol session on one page target."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.next_id = 0

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        my_id = self.next_id
        await self.ws.send(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.recv())
            if msg.get("id") == my_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))

    async def evaluate(self, expression: str) -> Any:
        r = await self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return r.get("result", {}).get("value")


async def _shoot(devtools_port: int, url: str, width: int, height: int, settle_s: float,
                 timeout_s: float, ready_text: list[str]) -> tuple[bytes, str]:
    import websockets

    targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json/list").read())
    page = next(t for t in targets if t.get("type") == "page")
    async with websockets.connect(page["webSocketDebuggerUrl"], max_size=None) as ws:
        cdp = _Cdp(ws)
        await cdp.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                       mobile=False)
        await cdp.call("Page.enable")
        await cdp.call("Page.navigate", url=url)
        deadline = time.monotonic() + timeout_s
        text = ""
        while time.monotonic() < deadline:
            await asyncio.sleep(1.0)
            text = str(await cdp.evaluate("document.body ? document.body.innerText : ''"))
            if all(t in text for t in ready_text):
                break
        # the panels get the whole width: close the left sidebar (panel settings), if the app opened it
        await cdp.evaluate("document.querySelector('[data-testid=\"sidebar-close-left\"]')?.click()")
        await asyncio.sleep(settle_s)  # plots draw in workers after their data arrives
        text = str(await cdp.evaluate("document.body ? document.body.innerText : ''"))
        shot = await cdp.call("Page.captureScreenshot", format="png")
        return base64.b64decode(shot["data"]), text


def _shrink(png: bytes, max_bytes: int) -> bytes:
    """Fewer colours (a UI has few) until the PNG fits; Pillow comes with matplotlib."""
    if len(png) <= max_bytes:
        return png
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    for colors in (256, 128, 64):
        out = io.BytesIO()
        img.quantize(colors=colors, method=Image.Quantize.MEDIANCUT).save(out, "PNG", optimize=True)
        if out.tell() <= max_bytes:
            break
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--app", type=Path, required=True, help="a Lichtblick web build (its web/.webpack folder)")
    p.add_argument("--mcap", type=Path, required=True, help="the recording (demo --record DIR: DIR/session.mcap)")
    p.add_argument("--layout", type=Path, default=LAYOUT, help="the layout to import (default: docs')")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    p.add_argument("--at", type=float, default=1.0, help="seconds after the first collision to show (default 1)")
    p.add_argument("--size", default="1600x900", help="viewport WIDTHxHEIGHT (default 1600x900)")
    p.add_argument("--chromium", default=shutil.which("chromium") or "chromium")
    p.add_argument("--settle", type=float, default=40.0,
                   help="seconds to let the app load the whole file and draw (default 40; 8 s drew only 2 of 12 s)")
    p.add_argument("--max-kb", type=int, default=300, help="shrink the PNG's palette to fit (default 300)")
    args = p.parse_args(argv)
    for path, what in ((args.app / "index.html", "--app"), (args.mcap, "--mcap"), (args.layout, "--layout")):
        if not path.is_file():
            print(f"screenshot_layout: {what}: no file {path}", file=sys.stderr)
            return 2
    width, height = (int(v) for v in args.size.lower().split("x"))
    server = _serve(args.app.resolve(), args.mcap.resolve(), args.layout.resolve())
    base = f"http://127.0.0.1:{server.server_address[1]}"
    at = _rfc3339(_default_time_ns(args.mcap, args.at))
    url = (f"{base}/?ds=remote-file&ds.url={base}/data/session.mcap"
           f"&layoutUrl={base}/data/layout.json&time={at}")
    with tempfile.TemporaryDirectory() as profile:
        browser = subprocess.Popen(
            [args.chromium, "--headless=new", "--no-sandbox", "--no-first-run", "--disable-extensions",
             "--enable-unsafe-swiftshader", f"--user-data-dir={profile}", "--remote-debugging-port=0",
             f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            assert browser.stderr is not None
            port = None
            for line in browser.stderr:
                m = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
                if m:
                    port = int(m[1])
                    break
            if port is None:
                print("screenshot_layout: chromium did not start its DevTools server", file=sys.stderr)
                return 1
            threading.Thread(target=lambda: browser.stderr and browser.stderr.read(), daemon=True).start()
            titles = [c.get("foxglovePanelTitle", "") for c in
                      json.loads(args.layout.read_text(encoding="utf-8"))["configById"].values()]
            png, text = asyncio.run(_shoot(port, url, width, height, args.settle, 90.0,
                                           [t for t in titles if t][:2]))
        finally:
            browser.terminate()
            browser.wait(10)
            server.shutdown()
    png = _shrink(png, args.max_kb * 1024)
    args.out.write_bytes(png)
    print(f"{args.out}: {len(png) // 1024} KiB, {width}x{height}, {args.mcap} at {at} ({url})")
    if os.environ.get("SCREENSHOT_TEXT"):
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
