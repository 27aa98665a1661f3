"""A recording opened in rerun's web viewer (headless Chromium, loopback only) shows the map and
the 3-D view of the default blueprint, with no error in the browser console."""

import asyncio
import base64
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import tomllib
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import DEMO_SCENARIO
from experiments.config import list_scenarios, parse_scenario
from experiments.map_view import COLORS
from experiments.runner import run_episode

WINDOW = (1600, 900)
CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run",
                  "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                  f"--window-size={WINDOW[0]},{WINDOW[1]}", "--remote-debugging-address=127.0.0.1",
                  "--remote-debugging-port=0"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """End ``proc`` and everything it started (its own session: the ``rerun`` entry point runs
    the viewer server as a child process; Chromium runs renderer processes)."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(15)
    except ProcessLookupError:
        pass
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(15)


def _browser() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-packages.txt)")
    return exe


#: Pedestrian-coloured pixels that show people drawn: the map shows the whole crowd; the 3-D view
#: opens framed on Qolo, so only the one or two people near it are in view.
SEEN_PIXELS = {"map": 300, "3d": 100}


def _seen_enough(seen: dict) -> bool:
    return bool(seen) and all(seen[k] > n for k, n in SEEN_PIXELS.items())


def _content(png: bytes) -> dict:
    """Pedestrian-coloured pixels in the map (upper left) and the 3-D view (upper right)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    h, w = img.shape[:2]
    ped = np.all(np.abs(img - np.asarray(COLORS["pedestrian"])) <= 45, axis=-1)
    top = slice(int(0.05 * h), int(0.7 * h))
    return {"map": int(ped[top, : w // 2].sum()), "3d": int(ped[top, w // 2:].sum())}


async def _screenshot(browser: str, url: str, user_dir: Path, deadline_s: float):
    proc = subprocess.Popen([browser, *CHROMIUM_FLAGS, f"--user-data-dir={user_dir}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    import websockets

    try:
        active = user_dir / "DevToolsActivePort"
        t0 = time.monotonic()
        while not (active.exists() and active.read_text().strip()):
            assert time.monotonic() - t0 < 60, "chromium did not open its debugging port"
            await asyncio.sleep(0.2)
        port = int(active.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            page = next(t for t in json.load(r) if t["type"] == "page")
        async with websockets.connect(page["webSocketDebuggerUrl"], max_size=2**27) as ws:
            ids, events = iter(range(1, 10**6)), []

            async def call(method, **params):
                mid = next(ids)
                await ws.send(json.dumps({"id": mid, "method": method, "params": params}))
                while True:
                    msg = json.loads(await ws.recv())
                    if msg.get("id") == mid:
                        return msg.get("result", {})
                    events.append(msg)

            for domain in ("Runtime", "Log", "Page", "Network"):
                await call(f"{domain}.enable")
            await call("Page.navigate", url=url)
            png, seen = b"", {}
            t0 = time.monotonic()
            while time.monotonic() - t0 < deadline_s:  # wasm start-up on a software rasteriser
                await asyncio.sleep(3.0)
                png = base64.b64decode((await call("Page.captureScreenshot", format="png"))["data"])
                seen = _content(png)
                if _seen_enough(seen):
                    await asyncio.sleep(3.0)  # let late errors reach the console
                    png = base64.b64decode((await call("Page.captureScreenshot", format="png"))["data"])
                    break
            return png, seen, events
    finally:
        _stop(proc)


def _failed_requests(events) -> list:
    urls, failed = {}, []
    for e in events:
        p = e.get("params", {})
        if e.get("method") == "Network.requestWillBeSent":
            urls[p["requestId"]] = p["request"]["url"]
        elif e.get("method") == "Network.loadingFailed":
            failed.append(urls.get(p["requestId"], "?"))
    return failed


def _is_local(url: str) -> bool:
    return url.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:"))


def _errors(events) -> list:
    """Console errors and exceptions, except the viewer's own fetches from the internet (web
    fonts, the examples manifest) failing on this offline machine."""
    offline = [u for u in _failed_requests(events) if not _is_local(u)]
    out = []
    for e in events:
        p = e.get("params", {})
        if e.get("method") == "Log.entryAdded" and p["entry"]["level"] == "error":
            text, url = p["entry"].get("text", ""), p["entry"].get("url", "")
            if (url and not _is_local(url)) or (offline and "ERR_NAME_NOT_RESOLVED" in text):
                continue
            out.append(text)
        elif e.get("method") == "Runtime.consoleAPICalled" and p.get("type") == "error":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            if offline and text.startswith("TypeError: Failed to fetch"):
                continue
            out.append(text)
        elif e.get("method") == "Runtime.exceptionThrown":
            out.append(str(p.get("exceptionDetails", {}).get("text")))
    return out


def test_web_viewer_shows_map_and_3d_view_without_error(tmp_path):
    browser = _browser()
    rerun = Path(sys.executable).with_name("rerun")
    if not rerun.exists():
        pytest.skip("the rerun CLI is not installed beside this Python")
    data = tomllib.loads(list_scenarios()[DEMO_SCENARIO].read_text())
    data["duration_s"] = 3.0
    res = run_episode(parse_scenario(data, "demo"), seed=0, out_dir=tmp_path / "run", video=False, rerun=True)
    web, grpc = _free_port(), _free_port()
    server = subprocess.Popen(
        [str(rerun), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web), "--port", str(grpc),
         "--renderer", "webgl", str(res.recording)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        t0 = time.monotonic()
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2).close()
                break
            except OSError:
                assert server.poll() is None and time.monotonic() - t0 < 60, "rerun --serve-web did not start"
                time.sleep(0.3)
        url = (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
               "&renderer=webgl")
        png, seen, events = asyncio.run(_screenshot(browser, url, tmp_path / "chromium", 300.0))
    finally:
        _stop(server)
    (tmp_path / "viewer.png").write_bytes(png)
    assert _seen_enough(seen), seen  # pedestrians drawn in both views
    assert [u for u in _failed_requests(events) if _is_local(u)] == []  # viewer and data loaded
    assert _errors(events) == []
