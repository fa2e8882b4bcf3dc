"""Loads freeplay's page in Debian's headless Chromium during a run, and
reports what its DOM shows, twice a second apart, with a screenshot.

    browser_view.py URL --out REPORT.json --screenshot PAGE.png [--chromium PATH]

Chromium is driven over its DevTools protocol (a WebSocket, `websockets` from
PyPI): `--dump-dom` with a virtual-time budget runs the page's timers ahead
of the wall clock and dumps before a live WebSocket has delivered more than a
sample, so a live page is read this way instead. Chromium is started with the
flags this machine needs (no sandbox as root, no background networking), in a
fresh profile, and killed by PID at the end. It asserts nothing.
"""

import argparse
import asyncio
import base64
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import urllib.request

import websockets

READ_DOM = """(() => {
  const sum = document.getElementById('summary');
  const panels = [...document.querySelectorAll('section.surface')].map(s => ({
    surface: s.dataset.surface, samples: Number(s.dataset.samples || 0), state: s.dataset.state || null,
    flag: s.dataset.flag || null, last_step: s.dataset.lastStep ? Number(s.dataset.lastStep) : null,
    last_pitch_rad: s.dataset.lastPitchRad || null, last_stamp_ns: s.dataset.lastStampNs || null,
    text: s.innerText }));
  const rows = [...document.querySelectorAll('#fleet tbody tr')].map(r => r.dataset.surface);
  return JSON.stringify({ samples: Number(sum.dataset.samples), connected: document.getElementById('connection').dataset.connected,
    title: document.getElementById('title').textContent, panels, rows, airspeed: document.getElementById('airspeed').textContent });
})()"""


async def cdp(ws_url, url, out, shot, wait_samples):
    async with websockets.connect(ws_url, max_size=None) as ws:
        ids = iter(range(1, 1 << 30))

        async def call(method, **params):
            i = next(ids)
            await ws.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                m = json.loads(await ws.recv())
                if m.get("id") == i:
                    if "error" in m:
                        raise RuntimeError(f"{method}: {m['error']}")
                    return m.get("result", {})

        async def dom():
            r = await call("Runtime.evaluate", expression=READ_DOM, returnByValue=True)
            return json.loads(r["result"]["value"])

        await call("Emulation.setDeviceMetricsOverride", width=1280, height=800, deviceScaleFactor=1, mobile=False)
        await call("Page.enable")
        await call("Page.navigate", url=url)
        first = None
        end = time.monotonic() + 20
        while time.monotonic() < end:
            await asyncio.sleep(0.2)
            try:
                d = await dom()
            except (RuntimeError, KeyError, json.JSONDecodeError):
                continue
            if d["samples"] >= wait_samples:
                first = d
                break
        await asyncio.sleep(1.0)
        second = await dom()
        await asyncio.sleep(0.5)  # one render after the last read
        png = await call("Page.captureScreenshot", format="png")
        with open(shot, "wb") as f:
            f.write(base64.b64decode(png["data"]))
        with open(out, "w") as f:
            json.dump({"first": first, "second": second}, f, indent=1)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("url")
    p.add_argument("--out", required=True)
    p.add_argument("--screenshot", required=True)
    p.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    p.add_argument("--wait-samples", type=int, default=10)
    a = p.parse_args()
    profile = tempfile.mkdtemp(prefix="freeplay-chromium-")
    proc = subprocess.Popen(
        [a.chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={profile}", "--remote-debugging-port=0", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        ws_browser = None
        end = time.monotonic() + 30
        while time.monotonic() < end and ws_browser is None:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                raise SystemExit(f"chromium exited with {proc.returncode}")
            m = re.search(r"DevTools listening on (ws://\S+)", line)
            if m:
                ws_browser = m.group(1)
        if ws_browser is None:
            raise SystemExit("chromium never said where DevTools listens")
        port = re.search(r":(\d+)/", ws_browser).group(1)
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
        page = next(t for t in targets if t.get("type") == "page")
        asyncio.run(asyncio.wait_for(cdp(page["webSocketDebuggerUrl"], a.url, a.out, a.screenshot, a.wait_samples), 60))
    finally:
        proc.kill()
        proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    main()
