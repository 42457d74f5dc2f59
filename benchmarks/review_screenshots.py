"""Screenshots of the session review (``kafsim view``) in the real Rerun viewer, headless.

Runs three sessions (the default paper-sim session, the stuck-encoder fault session and, as a
"candidate" against the default as baseline, paper-sim with ideal sensors), converts them with the
same code as ``kafsim view`` (one session, and A vs B), starts ``rerun --headless`` on each .rrd
(the blueprint is inside it) with Mesa's software Vulkan (lavapipe, Debian ``mesa-vulkan-drivers``),
drives it with ``rerun.experimental.ViewerClient`` and saves PNGs:

- ``docs/review-fault.png``: the fault session, overview tab (tracking, controller state, flags),
  with the selection panel open on the recording's properties;
- ``docs/review-fault-controller.png``: the same session, the controller tab (every status flag,
  close-ups around the trip);
- ``docs/review-compare.png``: ``kafsim view A B``: the default session (A) against the same
  session with ideal sensors (B), overlaid.

Usage::

    .venv/bin/python benchmarks/review_screenshots.py [--out docs] [--only fault]

Exit status 2 (with the reason) where the viewer cannot run: no lavapipe ICD, no rerun CLI.
tests/test_review_screenshots.py runs it on one session.
"""

from __future__ import annotations

import argparse
import glob
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["viewer_environment", "HeadlessViewer", "SHOTS", "main"]

REPO = Path(__file__).resolve().parent.parent
#: where Debian's mesa-vulkan-drivers puts the lavapipe ICD (also looked for elsewhere)
ICD_GLOBS = ["/usr/share/vulkan/icd.d/lvp_icd*.json", "/etc/vulkan/icd.d/lvp_icd*.json",
             "/usr/local/share/vulkan/icd.d/lvp_icd*.json"]
WINDOW = (1920, 1080)


def viewer_environment() -> tuple[dict | None, str]:
    """(environment for a headless viewer, "") or (None, the reason it cannot run here)."""
    from kafsim.cli.commands.view import rerun_executable
    try:
        rerun_executable()
    except Exception as exc:  # noqa: BLE001 - any reason is a reason to skip
        return None, str(exc)
    icds = [p for g in ICD_GLOBS for p in sorted(glob.glob(g))]
    if not icds:
        return None, "no lavapipe Vulkan ICD (Debian package mesa-vulkan-drivers) is installed"
    libs = glob.glob("/usr/lib/*/libvulkan.so.1") + glob.glob("/usr/lib/libvulkan.so.1")
    if not libs:
        return None, "no Vulkan loader libvulkan.so.1 (Debian package libvulkan1) is installed"
    env = dict(os.environ, VK_ICD_FILENAMES=icds[0], WGPU_BACKEND="vulkan")
    return env, ""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class HeadlessViewer:
    """``rerun --headless FILE`` on a free port, driven through ViewerClient."""

    def __init__(self, rrd: Path, env: dict, timeout_s: float = 120.0):
        from kafsim.cli.commands.view import rerun_executable
        from rerun.experimental import ViewerClient
        self.port = _free_port()
        self.log = tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False)
        # its own process group: the ``rerun`` entry point starts the viewer binary as a child,
        # and close() must end both
        self.proc = subprocess.Popen([rerun_executable(), "--headless", "--port", str(self.port), str(rrd)],
                                     env=env, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.client = ViewerClient.connect(f"rerun+http://127.0.0.1:{self.port}/proxy")
                state = self.client.get_state()
                if state.active_recording and not state.loading:
                    break
            except Exception:  # noqa: BLE001 - not up yet
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise RuntimeError(f"the headless viewer did not come up: {Path(self.log.name).read_text()[-2000:]}")
            time.sleep(0.5)

    def state(self):
        return self.client.get_state()

    def arrange(self, tab: int = 0, properties: bool = False) -> None:
        """Show tab ``tab`` of the layout's tab container; open the selection panel (which shows
        the recording's properties) if ``properties``."""
        data = self.client.get_blueprint().blueprint
        for key, arch in data.items():
            c = arch.get("ContainerBlueprint")
            if c and str(c.get("container_kind", "")).lower().endswith("tabs"):
                kids = c.get("contents") or []
                if tab < len(kids):
                    c["active_tab"] = kids[tab]
            if key == "/selection_panel" and properties:
                arch["PanelBlueprint"]["state"] = "Expanded"
        self.client.set_blueprint(data, of="recording")

    def screenshot(self, png: Path, time_s: float | None = None) -> Path:
        from kafsim.orchestrator.recording.review import TIMELINE
        if time_s is not None:
            self.client.set_time(TIMELINE, duration=float(time_s), play_state="paused")
        png = Path(png).resolve()
        png.parent.mkdir(parents=True, exist_ok=True)
        # the viewer streams the recording in and paints over several frames: take pictures until
        # two in a row are the same (at most ``tries``)
        last, tries = None, 8
        for _ in range(tries):
            time.sleep(1.0)
            shot = self.client.take_screenshot()
            if shot == last and not self.state().loading:
                break
            last = shot
        png.write_bytes(shot)
        return png

    def close(self) -> None:
        """End the viewer and its launcher: the process group started for them, nothing else."""
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.killpg(self.proc.pid, 0)             # anyone left in the group?
            except ProcessLookupError:
                break
            time.sleep(0.2)
        else:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            self.proc.wait()
        self.log.close()
        os.unlink(self.log.name)

    def __enter__(self) -> "HeadlessViewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: screenshot name -> sessions (scenario, ``kafsim run`` options), tab index, time cursor (s), and
#: whether the selection panel (the recording properties) is open
SHOTS = {
    "fault": {"sessions": [("fault-stuck-encoder", "fault-stuck-encoder", [])], "tab": 0, "time_s": 9.0,
              "properties": True},
    "fault-controller": {"sessions": [("fault-stuck-encoder", "fault-stuck-encoder", [])], "tab": 4, "time_s": 12.05,
                         "properties": False},
    "compare": {"sessions": [("baseline", "paper-sim", ["--subject", "2"]),
                             ("candidate-ideal-sensors", "paper-sim", ["--subject", "2", "--no-quantisation"])],
                "tab": 0, "time_s": 30.0, "properties": False},
}


def _record(work: Path, name: str, scenario: str, opts: list[str]) -> Path:
    path = work / f"{name}.mcap"
    if not path.exists():
        proc = subprocess.run([sys.executable, "-m", "kafsim.cli", "run", scenario, *opts,
                               "--record", str(path), "--quiet"], capture_output=True, text=True)
        if proc.returncode not in (0, 3):
            raise RuntimeError(f"kafsim run {scenario} failed: {proc.stderr}")
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(REPO / "docs"), help="folder of the PNGs (default docs/)")
    p.add_argument("--only", action="append", choices=sorted(SHOTS), help="only these screenshots")
    p.add_argument("--work", help="folder for the recordings and .rrd files (default: a temporary one)")
    args = p.parse_args(argv)
    env, why = viewer_environment()
    if env is None:
        print(f"review_screenshots: cannot run the viewer here: {why}", file=sys.stderr)
        return 2
    from kafsim.orchestrator.recording.review import write_review
    out = Path(args.out)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work or tmp)
        work.mkdir(parents=True, exist_ok=True)
        for name in args.only or list(SHOTS):
            shot = SHOTS[name]
            mcaps = [_record(work, name_, sc, opts) for name_, sc, opts in shot["sessions"]]
            rrd, _ = write_review(mcaps, work / f"review-{name}.rrd")
            with HeadlessViewer(rrd, env) as v:
                v.arrange(tab=shot["tab"], properties=shot["properties"])
                png = v.screenshot(out / f"review-{name}.png", shot["time_s"])
            print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
