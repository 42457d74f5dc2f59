"""Issue 22, point 5: ``kafsim view`` without a display, and ``kafsim view --web`` in a real browser.

The browser test starts ``kafsim view RUN.mcap --web``, waits for the URL it prints, loads it in
Debian's headless Chromium (driven over the DevTools protocol on the loopback), takes screenshots
until the plots are drawn (the software rasterizer of a machine without a GPU needs tens of seconds),
checks the screenshot, then ends kafsim with Ctrl-C (SIGINT) and checks that both ports are closed.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from tests.cli_helpers import REPO, as_from_a_terminal, kafsim

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    rec = tmp_path_factory.mktemp("view") / "run.mcap"
    proc = kafsim("run", "paper-sim", "--subject", "2", "--duration", "2", "--quiet", "--record", rec)
    assert proc.returncode == 0, proc.stderr
    return rec


def test_view_without_a_display_says_so_and_offers_web_and_rrd_only(recording):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-m", "kafsim.cli", "view", str(recording)], cwd=REPO,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr and "EventLoopError" in proc.stderr   # named, not raised
    assert "no display" in proc.stderr
    assert f"view {recording} --web" in proc.stderr and f"view {recording} --rrd-only" in proc.stderr
    assert recording.with_suffix(".rrd").is_file()          # the review is written all the same


def test_web_port_needs_web(recording):
    from tests.cli_helpers import assert_clean_input_error
    assert_clean_input_error(kafsim("view", recording, "--web-port", "9999"), "--web-port", "--web")
    assert_clean_input_error(kafsim("view", recording, "--web", "--rrd-only"), "--web", "--rrd-only")


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


def plots_drawn(png: bytes) -> dict:
    """Pixels of the plot lines in the left part of the viewer (the tabs of time-series plots):
    strongly coloured pixels by hue family. The loading screen and an empty viewer have none."""
    import io
    import numpy as np
    from PIL import Image
    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    h = a.shape[0]
    region = a[int(0.12 * h):int(0.95 * h), : int(0.64 * a.shape[1])]
    r, g, b = region[..., 0], region[..., 1], region[..., 2]
    mx, mn = region.max(axis=2), region.min(axis=2)
    strong = (mx - mn > 80) & (mx > 120)
    return {"blue": int((strong & (b == mx)).sum()), "orange": int((strong & (r == mx) & (g > b + 40)).sum()),
            "green": int((strong & (g == mx)).sum()), "total": int(strong.sum())}


async def _screenshots(url: str, out_dir: Path, deadline: float):
    """Load ``url`` in headless Chromium; yield a PNG screenshot every few seconds until ``deadline``."""
    from tornado.websocket import websocket_connect
    profile = tempfile.mkdtemp(prefix="kafsim-chromium-")
    browser = subprocess.Popen([CHROMIUM, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader",
                                "--use-angle=swiftshader", "--window-size=1400,900", f"--user-data-dir={profile}",
                                "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0", url],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        active = Path(profile) / "DevToolsActivePort"
        while not (active.is_file() and active.read_text().strip()):
            assert browser.poll() is None, "chromium ended at start-up"
            assert time.monotonic() < deadline, "chromium did not open its DevTools port"
            await asyncio.sleep(0.2)
        port = int(active.read_text().split()[0])
        page = None
        while page is None:
            targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
            page = next((t for t in targets if t["type"] == "page" and t["url"].startswith("http://127.0.0.1")), None)
            assert time.monotonic() < deadline, f"chromium has no page on {url}: {targets}"
            await asyncio.sleep(0.2)
        ws = await websocket_connect(page["webSocketDebuggerUrl"], max_message_size=256 << 20)
        n = 0
        while time.monotonic() < deadline:
            await asyncio.sleep(3)
            n += 1
            await ws.write_message(json.dumps({"id": n, "method": "Page.captureScreenshot",
                                               "params": {"format": "png"}}))
            while True:
                msg = json.loads(await asyncio.wait_for(ws.read_message(), timeout=120))
                if msg.get("id") == n:
                    break
            png = base64.b64decode(msg["result"]["data"])
            (out_dir / "web-viewer.png").write_bytes(png)
            yield png
    finally:
        os.killpg(browser.pid, signal.SIGKILL)
        browser.wait()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian package chromium: make system-deps)")
def test_web_viewer_shows_the_plots_in_a_real_browser(recording, tmp_path):
    pytest.importorskip("tornado", reason="tornado (installed with kafsim[cluster]) drives Chromium's DevTools")
    pytest.importorskip("PIL", reason="Pillow (a matplotlib dependency) reads the screenshot")
    env = dict(os.environ, BROWSER="true")          # rerun must not try to open a browser of its own
    view = subprocess.Popen([sys.executable, "-m", "kafsim.cli", "view", str(recording), "--web"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=as_from_a_terminal)
    try:
        url = None
        for line in view.stdout:                     # waits on kafsim's line, which follows the server's start
            m = re.match(r"web viewer: (http://\S+)", line)
            if m:
                url = m.group(1)
                break
        assert url, view.stderr.read() if view.poll() is not None else "no URL printed"
        m = re.match(r"http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A(\d+)%2Fproxy$", url)
        assert m, url                                 # loopback only, for the page and for the data
        web_port, grpc_port = int(m.group(1)), int(m.group(2))
        assert _listening(web_port) and _listening(grpc_port)

        async def until_drawn():
            last = None
            async for png in _screenshots(url, tmp_path, time.monotonic() + 420):
                last = plots_drawn(png)
                if last["blue"] > 500 and last["orange"] > 500 and last["green"] > 500:
                    return last
            return last
        found = asyncio.run(until_drawn())
        assert found and found["blue"] > 500 and found["orange"] > 500 and found["green"] > 500, \
            (found, tmp_path / "web-viewer.png")
        view.send_signal(signal.SIGINT)              # Ctrl-C
        assert view.wait(timeout=60) == 0
        assert "web viewer stopped" in view.stderr.read()
        t_end = time.monotonic() + 30
        while (_listening(web_port) or _listening(grpc_port)) and time.monotonic() < t_end:
            time.sleep(0.5)
        assert not _listening(web_port) and not _listening(grpc_port), "the viewer outlived kafsim view"
    finally:
        if view.poll() is None:                      # SIGTERM: kafsim stops its viewer's process group too
            view.terminate()
            try:
                view.wait(timeout=60)
            except subprocess.TimeoutExpired:
                view.kill()
                view.wait()


def test_plot_detector_sees_no_plots_on_a_blank_page():
    """The screenshot check is not trivially true: a uniform dark page (the loading screen) fails it."""
    import io
    from PIL import Image
    buf = io.BytesIO()
    Image.new("RGB", (1400, 757), (13, 16, 17)).save(buf, format="PNG")
    assert plots_drawn(buf.getvalue())["total"] == 0
